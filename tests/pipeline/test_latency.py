"""Latency models: each kind's draws, keyed (the same key, the same draw), and their errors in a graph."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import GraphError, UserError
from pipeline.graph import parse_graph
from pipeline.latency import Empirical, LatencyModel, LatencySpec, keyed_rng
from tests.pipeline.graphs import toy_chain

MS = 1_000_000


def test_fixed_and_measured() -> None:
    assert LatencyModel(LatencySpec(fixed_ms=12.5), "s", 0).draw_ns(999, "ep", 1) == 12_500_000
    measured = LatencyModel(None, "s", 0)
    assert measured.measured and measured.draw_ns(4321, "ep", 1) == 4321


def test_lognormal_draws_are_keyed_not_streamed() -> None:
    spec = LatencySpec.model_validate({"lognormal": {"median_ms": 100, "sigma": 0.5, "floor_ms": 30}})
    a, b = LatencyModel(spec, "detector", 0), LatencyModel(spec, "detector", 0)
    first = [a.draw_ns(0, "ep-1", k) for k in range(200)]
    assert [b.draw_ns(0, "ep-1", k) for k in reversed(range(200))] == first[::-1]  # order does not matter
    assert first != [a.draw_ns(0, "ep-2", k) for k in range(200)]
    assert min(first) >= 30 * MS
    assert np.median(first) == pytest.approx(100 * MS, rel=0.15)
    assert LatencyModel(spec, "mapper", 0).draw_ns(0, "ep-1", 0) != first[0]  # the stage is in the key
    assert LatencyModel(spec, "detector", 1).draw_ns(0, "ep-1", 0) != first[0]  # and the seed


def test_empirical_draws_from_a_runs_trace(tmp_path: Path) -> None:
    trace = {"traceEvents": [{"name": "thread_name", "ph": "M", "pid": 1, "tid": 1, "args": {"name": "detector"}},
                             *({"name": "detector", "ph": "X", "pid": 1, "tid": 1, "ts": i, "dur": d * 1000,
                                "args": {}} for i, d in enumerate((10, 20, 30)))]}
    (tmp_path / "trace.json").write_text(json.dumps(trace))
    model = LatencyModel(LatencySpec(empirical=Empirical(run=str(tmp_path), scale=2.0)), "detector", 0)
    draws = {model.draw_ns(0, "ep", k) for k in range(100)}
    assert draws == {20 * MS, 40 * MS, 60 * MS}
    assert model.describe()["empirical_samples"] == 3
    with pytest.raises(UserError, match=r"no step times of stage 'mapper'"):
        LatencyModel(LatencySpec(empirical=Empirical(run=str(tmp_path))), "mapper", 0)
    with pytest.raises(UserError, match=r"no trace\.json or latencies\.json"):
        LatencyModel(LatencySpec(empirical=Empirical(run=str(tmp_path / "none"))), "mapper", 0)


def test_request_kinds_have_their_own_models_and_choose_a_cost_per_candidate() -> None:
    spec = LatencySpec.model_validate({"fixed_ms": 1000,
                                       "kinds": {"choose": {"fixed_ms": 200, "per_candidate_ms": 50}}})
    model = LatencyModel(spec, "vlm", 0)
    assert model.draw_ns(0, 0, 1, kind="choose", candidates=4) == 400 * MS
    assert model.draw_ns(0, 0, 1, kind="verify") == 1000 * MS


def test_keyed_rng_is_stable_across_runs() -> None:
    assert keyed_rng(0, "semantic", "3-1", 42).random() == keyed_rng(0, "semantic", "3-1", 42).random()
    assert keyed_rng(0, "semantic", "3-1", 42).random() != keyed_rng(0, "semantic", "3-1", 43).random()


@pytest.mark.parametrize(("latency", "expected"), [
    ({"fixed_ms": 1, "lognormal": {"median_ms": 2}},
     "stages.relay.latency: give one latency model, not fixed_ms and lognormal"),
    ({"fixed_ms": -1}, "stages.relay.latency.fixed_ms: Input should be greater than or equal to 0"),
    ({"lognormal": {"sigma": 0.3}}, "stages.relay.latency.lognormal.median_ms: required field is missing"),
    ({"fixed": 3}, "stages.relay.latency.fixed: unknown key"),
    ({"kinds": {"answer": {"fixed_ms": 1}}}, "stages.relay.latency.kinds.answer"),
])
def test_a_bad_latency_names_its_field(latency: dict, expected: str) -> None:
    doc = toy_chain()
    doc["stages"]["relay"]["latency"] = latency
    with pytest.raises(GraphError) as info:
        parse_graph(doc, "g.yaml")
    assert str(info.value).startswith(f"g.yaml: {expected}"), str(info.value)
