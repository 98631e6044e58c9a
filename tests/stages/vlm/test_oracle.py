"""The oracle STAND-IN: accuracy and latency as set, seeded, answered from the truth only."""

from __future__ import annotations

import numpy as np
import pytest

from stages.common import messages as m
from stages.vlm.backends.base import Job
from stages.vlm.backends.oracle import OracleBackend, OracleConfig
from stages.vlm.service import VlmService
from tests.stages.vlm.helpers import MS, request

TRUTH = m.TruthMeta(index=0, episode="0", category="bed", objects=[(3.0, 4.0), (-5.0, 0.0)], radius_m=1.0)


def job(p, truth=TRUTH) -> Job:
    return Job(p.request, p.stamp_ns, truth)


def test_verify_accuracy_is_the_set_one_and_seeded() -> None:
    be = OracleBackend(OracleConfig(verify_accuracy=0.8, sigma=0.0))
    near = [be.answer(job(request(i, points=[(3.2, 4.1)]))).p_yes for i in range(2000)]
    far = [be.answer(job(request(i, points=[(0.0, 0.0)]))).p_yes for i in range(2000)]
    assert np.mean(np.array(near) > 0.5) == pytest.approx(0.8, abs=0.03)
    assert np.mean(np.array(far) < 0.5) == pytest.approx(0.8, abs=0.03)
    again = [OracleBackend(OracleConfig(verify_accuracy=0.8)).answer(job(request(i, points=[(3.2, 4.1)]))).p_yes
             for i in range(2000)]
    assert again == near  # the same seed, the same flips
    other = [OracleBackend(OracleConfig(verify_accuracy=0.8, seed=1)).answer(job(request(i, points=[(3.2, 4.1)]))).p_yes
             for i in range(2000)]
    assert other != near


def test_perfect_oracle_verifies_by_radius_and_chooses_the_nearest_point() -> None:
    be = OracleBackend(OracleConfig(verify_accuracy=1.0, choose_accuracy=1.0))
    assert be.answer(job(request(1, points=[(3.9, 4.0)]))).p_yes == 0.97  # 0.9 m from a bed
    assert be.answer(job(request(2, points=[(4.1, 4.0)]))).p_yes == 0.03  # 1.1 m
    pts = [(10.0, 10.0), (-4.0, 1.0), (2.0, 2.0)] + [(20.0, float(i)) for i in range(10)]  # 13 candidates
    r = be.answer(job(request(3, "choose", candidates=[str(i) for i in range(13)], points=pts)))
    assert r.choice == 1 and int(np.argmax(r.probs)) == 1 and sum(r.probs) == pytest.approx(1.0)


def test_choose_accuracy_and_the_choice_is_always_the_argmax() -> None:
    be = OracleBackend(OracleConfig(choose_accuracy=0.7))
    pts = [(3.0, 4.5), (0.0, 0.0), (9.0, 9.0)]
    rs = [be.answer(job(request(i, "choose", candidates=["a", "b", "c"], points=pts))) for i in range(2000)]
    assert np.mean([r.choice == 0 for r in rs]) == pytest.approx(0.7, abs=0.03)
    assert all(r.choice == int(np.argmax(r.probs)) for r in rs)


def test_latency_is_lognormal_around_the_median_and_the_answer_is_held_until_then() -> None:
    be = OracleBackend(OracleConfig(median_ms=500, sigma=0.5))
    lat = np.array([be.latency_ms(job(request(i))) for i in range(4000)])
    assert np.median(lat) == pytest.approx(500, rel=0.05)
    assert np.std(np.log(lat)) == pytest.approx(0.5, rel=0.05)
    fixed = OracleBackend(OracleConfig(median_ms=300, sigma=0.0))
    svc = VlmService(fixed)
    svc.tick(100 * MS, [request(1, points=[(3.0, 4.0)], stamp_ms=100, deadline_ms=2000)], TRUTH)
    assert svc.pop_answer(100 * MS) is None
    svc.tick(399 * MS)
    assert svc.pop_answer(399 * MS) is None  # stamp + latency = 400 ms
    svc.tick(401 * MS)
    a = svc.pop_answer(401 * MS)
    assert a.p_yes is not None and a.latency_ms == pytest.approx(301) and a.backend == "oracle"


def test_a_latency_past_the_deadline_is_answered_expired_at_the_deadline() -> None:
    svc = VlmService(OracleBackend(OracleConfig(median_ms=800, sigma=0.0)))
    svc.tick(0, [request(1, points=[(3.0, 4.0)], deadline_ms=500)], TRUTH)
    svc.tick(499 * MS)
    assert svc.pop_answer(499 * MS) is None
    svc.tick(500 * MS)
    assert svc.pop_answer(500 * MS).error == "expired"


def test_no_truth_or_missing_points_are_errors_not_answers() -> None:
    be = OracleBackend(OracleConfig())
    svc = VlmService(be)
    svc.tick(0, [request(1)], None)
    assert svc.pop_answer(0).error == "unavailable"
    svc.tick(0, [request(2, index=0, points=[])], TRUTH)
    assert svc.pop_answer(0).error == "refused"
    svc.tick(0, [request(3, index=1)], TRUTH)  # truth of episode 0 only
    assert svc.pop_answer(0).error == "unavailable"


def test_synonyms_from_the_table() -> None:
    be = OracleBackend(OracleConfig())
    assert be.answer(job(request(1, "synonyms", target="couch"))).synonyms == ["sofa"]
    r = be.answer(job(request(2, "synonyms", target="tv_monitor", candidates=["television", "monitor", "tv"])))
    assert r.synonyms == ["television", "tv"] and r.probs == [0.97, 0.03, 0.97]
