"""The single-process runner drives the same stage classes as the supervisor."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.graph import parse_graph
from pipeline.local import LocalPipeline
from pipeline.runner import StageError
from pipeline.stage import Out, StageContext
from shm import Message
from stages.toy import LatencyProbe, PassThrough
from tests.pipeline.graphs import toy_chain


def test_sequential_rounds_move_frames_down_the_chain(run_id: str) -> None:
    graph = parse_graph(toy_chain(work_ms=0), "<test>")
    with LocalPipeline(graph, run_id) as p:
        p.step_all(rounds=5)
        det = p.runners["detector"]
        assert det.stats.steps == 5
        prof = p.profile()
        assert prof["camera"]["steps"] == 5 and prof["relay"]["blind_gap_ms"]["p50"] is not None
        out = p.channels["detections"]
        assert out.seg.published() == 5


def test_threads_keep_rates(run_id: str) -> None:
    graph = parse_graph(toy_chain(camera_hz=50, detector_hz=10, work_ms=5), "<test>")
    with LocalPipeline(graph, run_id) as p:
        p.run_threads(1.5)
        prof = p.profile()
    assert 40 <= prof["camera"]["achieved_hz"] <= 55
    assert 8 <= prof["detector"]["achieved_hz"] <= 11
    assert prof["relay"]["steps"] >= 0.8 * prof["camera"]["steps"]


def test_a_stage_is_testable_with_plain_inputs() -> None:
    stage = PassThrough()
    stage.setup(StageContext("relay", "r", PassThrough.Params(), "real", None, 5.0, {}, {"out": None}, 1,  # type: ignore[dict-item]
                             None))  # type: ignore[arg-type]
    msg = Message(3, 100, 0.1, 3, {"origin_ns": 100}, {"rgb": np.zeros((2, 2, 3), np.uint8)})
    out = stage.step({"in": msg})
    assert isinstance(out["out"], Out) and out["out"].meta == {"origin_ns": 100}
    probe = LatencyProbe()
    probe.setup(StageContext("probe", "r", LatencyProbe.Params(), "real", None, 5.0, {}, {"lat": None}, 1,  # type: ignore[dict-item]
                             None))  # type: ignore[arg-type]
    res = probe.step({"in": msg})
    assert res["lat"].arrays["e2e_us"][0] > 0


def test_writing_an_undeclared_channel_is_a_contract_error(run_id: str) -> None:
    graph = parse_graph(toy_chain(work_ms=0), "<test>")
    with LocalPipeline(graph, run_id) as p:
        relay = p.runners["relay"]
        with pytest.raises(StageError, match=r"not in its writes \['relayed'\]"):
            relay.publish({"frames": {"rgb": np.zeros((60, 80, 3), np.uint8)}}, None)
