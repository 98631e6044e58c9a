"""The stage runner: borrowed inputs that get overwritten mid-step are never published."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import BaseModel, ConfigDict

from pipeline.graph import parse_graph
from pipeline.local import LocalPipeline
from pipeline.ports import Port
from pipeline.runner import StageError
from pipeline.stage import Inputs, Out, Outputs, Stage, StageContext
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


class Reading(BaseModel):
    model_config = ConfigDict(extra="forbid")
    value: float


class TypedReader(Stage):
    reads = {"in": Port(meta=Reading, any_arrays=True)}

    def setup(self, ctx: StageContext) -> None:
        self.seen: list[Reading | None] = []

    def step(self, inputs: Inputs) -> Outputs | None:
        self.seen.append(inputs["in"].meta if inputs["in"] is not None else None)
        return None


class TypedWriter(Stage):
    writes = {"out": Port(meta=Reading, any_arrays=True)}
    meta: object = None

    def step(self, inputs: Inputs) -> Outputs | None:
        return {"out": Out({"rgb": np.zeros((60, 80, 3), np.uint8)}, TypedWriter.meta)}


def typed_graph() -> dict:
    doc = toy_chain(work_ms=0)
    doc["stages"]["detector"] = {"impl": "tests.pipeline.test_runner:TypedReader", "rate_hz": 5, "budget_ms": 50,
                                 "reads": {"in": "relayed"}}
    doc["stages"]["relay"]["impl"] = "tests.pipeline.test_runner:TypedWriter"
    doc["stages"]["relay"]["reads"] = {}
    doc["stages"]["relay"].pop("trigger")
    doc["stages"]["relay"]["rate_hz"] = 5
    doc["channels"].pop("detections")
    return doc


def test_metas_are_parsed_into_the_port_schema_and_a_bad_one_is_skipped(run_id: str) -> None:
    with LocalPipeline(parse_graph(typed_graph(), "<test>"), run_id) as p:
        reader, channel = p.runners["detector"], p.channels["relayed"]
        channel.write({"rgb": np.zeros((60, 80, 3), np.uint8)}, {"value": 1.5})
        reader.step_once()
        channel.write({"rgb": np.zeros((60, 80, 3), np.uint8)}, {"value": "not a number"})
        reader.step_once()
        assert p.stages["detector"].seen == [Reading(value=1.5), Reading(value=1.5)]  # the bad one never arrived
        assert reader.stats.bad_inputs == 1


def test_an_output_meta_that_breaks_its_schema_is_the_writers_error(run_id: str) -> None:
    with LocalPipeline(parse_graph(typed_graph(), "<test>"), run_id) as p:
        writer = p.runners["relay"]
        for meta in ({"value": 2.0}, Reading(value=3.0)):
            TypedWriter.meta = meta
            writer.step_once()
        assert p.channels["relayed"].read().meta == {"value": 3.0}
        TypedWriter.meta = {"value": 1.0, "extra": True}
        with pytest.raises(StageError, match=r"port 'out' \(channel 'relayed'\): meta extra: Extra inputs"):
            writer.step_once()
