"""The stage runner: borrowed inputs that get overwritten mid-step are never published."""

from __future__ import annotations

import numpy as np

from pipeline.graph import parse_graph
from pipeline.local import LocalPipeline
from pipeline.stage import Inputs, Out, Outputs
from stages.toy import PassThrough
from tests.pipeline.graphs import toy_chain


def borrow_graph() -> dict:
    doc = toy_chain(work_ms=0)
    doc["stages"]["relay"]["inputs"] = "borrow"
    return doc


def test_borrowed_inputs_forward_without_copy(run_id: str) -> None:
    with LocalPipeline(parse_graph(borrow_graph(), "<test>"), run_id) as p:
        p.step_all(rounds=3)
        relay = p.runners["relay"]
        assert relay.stats.steps == 3 and relay.stats.torn_inputs == 0
        msg = p.channels["relayed"].read()
        words = msg.arrays["rgb"].reshape(-1)
        assert msg.seq == 3 and np.array_equal(words[:8], words[-8:])
        assert int(words[:8].view(np.uint64)[0]) == 3  # the camera's third frame, forwarded whole


class OverwrittenMidStep(PassThrough):
    """Forwards its borrowed input; when `lap_with` is set, first makes the upstream writer lap all
    of the slot's cells, so the borrowed cell is rewritten under the stage's feet."""

    lap_with = None

    def step(self, inputs: Inputs) -> Outputs | None:
        msg = inputs["in"]
        if OverwrittenMidStep.lap_with is not None:
            for _ in range(3):  # cells=3: the third write reuses the borrowed cell
                OverwrittenMidStep.lap_with.write({"rgb": np.zeros((60, 80, 3), np.uint8)})
        return {"out": Out(msg.arrays, msg.meta)}


def test_overwritten_borrow_is_dropped_not_published(run_id: str) -> None:
    doc = borrow_graph()
    doc["stages"]["relay"]["impl"] = "tests.pipeline.test_runner:OverwrittenMidStep"
    with LocalPipeline(parse_graph(doc, "<test>"), run_id) as p:
        p.step_all(rounds=1)
        relay = p.runners["relay"]
        assert p.channels["relayed"].latest_seq() == 1 and relay.stats.torn_inputs == 0
        OverwrittenMidStep.lap_with = p.runners["camera"].writers["frames"]
        try:
            relay.step_once()
        finally:
            OverwrittenMidStep.lap_with = None
        assert relay.stats.torn_inputs == 1
        assert p.channels["relayed"].latest_seq() == 1  # nothing torn reached the output
        relay.step_once()
        assert p.channels["relayed"].latest_seq() == 2
