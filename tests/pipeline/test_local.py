"""The single-process runner drives the same stage classes as the supervisor."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.graph import parse_graph
from pipeline.local import LocalPipeline
from pipeline.runner import StageError
from pipeline.stage import Out, received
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
    # Drift free: steps plus missed ticks over the span is the rate however loaded the machine is;
    # the achieved rate itself may sag (threads share the GIL), but not to half.
    for name, hz in (("camera", 50), ("detector", 10)):
        s = prof[name]
        accounted = (s["steps"] - 1 + s["missed_ticks"]) / ((s["steps"] - 1) / s["achieved_hz"])
        assert accounted == pytest.approx(hz, rel=0.1), s
        assert hz / 2 <= s["achieved_hz"] <= hz * 1.05, s
    assert prof["relay"]["steps"] >= 0.8 * prof["camera"]["steps"]


def test_a_stage_is_testable_with_plain_inputs() -> None:
    stage = PassThrough.for_test()
    msg = received({"rgb": np.zeros((2, 2, 3), np.uint8)}, {"origin_ns": 100}, seq=3)
    out = stage.step({"in": msg})
    assert isinstance(out["out"], Out) and out["out"].meta == {"origin_ns": 100}
    res = LatencyProbe.for_test().step({"in": msg})
    assert res["latency"].arrays["e2e_us"][0] > 0


def test_local_stages_get_the_supervised_context(run_id: str, tmp_path) -> None:
    """LocalPipeline builds each context the way a supervised process does: ports, dims, channels, run folder."""
    with LocalPipeline(parse_graph(toy_chain(work_ms=0), "<test>"), run_id, run_dir=tmp_path) as p:
        ctx = p.stages["relay"].ctx
        assert ctx.channels == {"in": "frames", "out": "relayed"} and ctx.run_dir == tmp_path
        assert set(ctx.reads) == {"in"} and set(ctx.writes) == {"out"}
        p.step_all(rounds=2)
        assert ctx.loop_stats() == {"steps": 2, "missed_ticks": 0}


def test_writing_an_undeclared_channel_is_a_contract_error(run_id: str) -> None:
    graph = parse_graph(toy_chain(work_ms=0), "<test>")
    with LocalPipeline(graph, run_id) as p:
        relay = p.runners["relay"]
        with pytest.raises(StageError, match=r"wrote port 'frames', which is not one of its mapped write ports"):
            relay.publish({"frames": {"rgb": np.zeros((60, 80, 3), np.uint8)}}, None)
