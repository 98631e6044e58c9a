"""The `local` backend on the real Gemma 3 270M GGUF, in process (slow: the model's own answers)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from stages.common.messages import VlmRequestMeta
from stages.vlm.backends.base import Job
from stages.vlm.backends.local import LocalBackend, LocalConfig
from stages.vlm.errors import VlmFailure
from tests.stages.vlm.helpers import req
from tools.vlm_probe import PROBES

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def local(gguf: Path) -> LocalBackend:
    be = LocalBackend(LocalConfig(model_path=str(gguf)))
    yield be
    be.close()


def ask(be: LocalBackend, kind: str, target: str, candidates: list[str], text: str = ""):
    meta = VlmRequestMeta(id=0, kind=kind, index=0, target=target, candidates=candidates, text=text,
                          deadline_ns=time.monotonic_ns() + 120 * 10**9)
    return be.answer(Job(meta, time.monotonic_ns()))


def test_an_obvious_yes_scores_above_an_obvious_no(local: LocalBackend) -> None:
    yes = ask(local, "verify", "bed", ["a bed (detector score 0.82), 2.1 m ahead"]).p_yes
    no = ask(local, "verify", "bed", ["a refrigerator (score 0.77), 2.0 m ahead, in the kitchen"]).p_yes
    assert 0 < no < yes < 1
    toilet = ask(local, "verify", "toilet", ["a toilet (score 0.74), 1.5 m to the left"]).p_yes
    chair = ask(local, "verify", "toilet", ["a chair (score 0.62), 1.5 m ahead, next to a desk"]).p_yes
    assert chair < toilet


def test_the_probe_set_separates_on_average(local: LocalBackend) -> None:
    ps = {True: [], False: []}
    for target, desc, truth in PROBES:
        ps[truth].append(ask(local, "verify", target, [desc]).p_yes)
    assert np.mean(ps[True]) > np.mean(ps[False]) + 0.05  # measured: 0.11 apart


def test_reusing_the_cached_prefix_gives_the_fresh_answer(local: LocalBackend, gguf: Path) -> None:
    ask(local, "verify", "couch", ["a couch (score 0.46), 2.5 m ahead"])  # leaves the few-shot prefix cached
    reused = ask(local, "verify", "couch", ["a bathtub (score 0.58), 1.6 m ahead, in a bathroom"]).p_yes
    fresh_be = LocalBackend(LocalConfig(model_path=str(gguf)))
    fresh = ask(fresh_be, "verify", "couch", ["a bathtub (score 0.58), 1.6 m ahead, in a bathroom"]).p_yes
    fresh_be.close()
    assert reused == pytest.approx(fresh, abs=1e-9)  # the same question, the same p_yes, whatever came before


def test_choose_any_number_of_candidates(local: LocalBackend) -> None:
    r = ask(local, "choose", "toilet", ["a living room with a couch and a tv", "a small room with a sink and a bathtub",
                                        "a kitchen with a table"])
    assert r.choice == 1 and len(r.probs) == 3 and sum(r.probs) == pytest.approx(1.0)
    many = ask(local, "choose", "bed", [f"a corridor, door number {i}" for i in range(12)])
    assert len(many.probs) == 12 and 0 <= many.choice < 12  # past the one-digit cap of the reference


def test_aliases_and_a_malformed_list_from_the_model(local: LocalBackend) -> None:
    assert ask(local, "synonyms", "bed", []).synonyms == ["mattress"]
    with pytest.raises(VlmFailure) as e:  # it repeats "'toilet', " past the token budget: the list never closes
        ask(local, "synonyms", "toilet", [])
    assert e.value.kind == "malformed"


def test_the_stage_steps_at_once_while_the_model_works(tmp_path, gguf: Path) -> None:
    from stages.vlm.stage import VlmStage

    s = VlmStage.for_test({"backend": {"name": "local", "model_path": str(gguf)}}, run_dir=tmp_path)
    long_choose = req(1, "choose", deadline_s=120, points=[(0.0, 0.0)] * 12)
    slowest, answers = 0.0, []
    inputs = {"requests": [long_choose, req(2, "verify", deadline_s=120, seq=2)], "truth": None}
    end = time.monotonic() + 120
    while len(answers) < 2 and time.monotonic() < end:
        t = time.monotonic()
        out = s.step(inputs)
        slowest = max(slowest, time.monotonic() - t)
        inputs = {"requests": [], "truth": None}
        if out:
            answers.append(out["answers"].meta)
        time.sleep(0.05)
    s.teardown()
    assert [a.id for a in answers] == [2, 1] and all(a.error is None for a in answers)  # verify first
    # 13 model calls of ~0.2 s each ran meanwhile; a step only hands over and collects. Generous bound for a
    # shared 2-core machine (a step takes well under 1 ms when the machine is quiet).
    assert slowest < 0.25
