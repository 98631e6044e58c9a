"""A ring port may write several messages in one step (a list of Out); a slot port takes one."""

from __future__ import annotations

from typing import Any

import pytest

from pipeline.graph import parse_graph
from pipeline.local import LocalPipeline
from pipeline.runner import StageError
from shm import Ring


def burst_graph(kind: str, size: int, depth: int = 8) -> dict[str, Any]:
    return {"channels": {"out": {"kind": kind, "depth": depth}},
            "stages": {"burst": {"impl": "stages.toy:Burst", "rate_hz": 10, "budget_ms": 50, "writes": ["out"],
                                 "params": {"size": size}}}}


def test_a_list_to_a_ring_is_published_in_order(run_id: str) -> None:
    with LocalPipeline(parse_graph(burst_graph("ring", 3), "<test>"), run_id) as p:
        reader = Ring.attach(run_id, "out")
        try:
            p.step_all(rounds=2)
            got = [(m.seq, m.meta["i"], int(m.arrays["i"][0])) for m in iter(reader.read, None)]
        finally:
            reader.close()
        assert got == [(i, i, i) for i in range(1, 7)]
        assert p.runners["burst"].stats.steps == 2


def test_an_empty_list_publishes_nothing(run_id: str) -> None:
    with LocalPipeline(parse_graph(burst_graph("ring", 0), "<test>"), run_id) as p:
        p.step_all()
        assert p.channels["out"].seg.published() == 0


def test_a_burst_over_the_depth_of_an_overwrite_ring_keeps_the_newest(run_id: str) -> None:
    with LocalPipeline(parse_graph(burst_graph("ring", 5, depth=4), "<test>"), run_id) as p:
        reader = Ring.attach(run_id, "out")
        try:
            p.step_all()
            assert [m.meta["i"] for m in iter(reader.read, None)] == [2, 3, 4, 5]
            assert reader.drops == 1
        finally:
            reader.close()


def test_a_list_to_a_slot_is_the_stages_error(run_id: str) -> None:
    with LocalPipeline(parse_graph(burst_graph("slot", 2), "<test>"), run_id) as p:
        with pytest.raises(StageError, match=r"port 'out' \(channel 'out'\): step\(\) returned a list of 2 for a "
                                             r"slot, which takes one Out"):
            p.step_all()
        assert p.channels["out"].seg.published() == 0  # nothing of it was published
