"""PassThrough, Slow and LatencyProbe: stages that forward what they read."""

from __future__ import annotations

import time
from typing import Literal

import numpy as np
from pydantic import Field

from pipeline.ports import Array, Port
from pipeline.stage import Inputs, Out, Outputs, Received, Stage, StageContext, StageParams


def _newest(value: Received | list[Received] | None) -> Received | None:
    if isinstance(value, list):
        return value[-1] if value else None
    return value


class PassThrough(Stage):
    """Forwards port `in` to port `out` unchanged (same arrays, same metadata)."""

    reads = {"in": Port(any_arrays=True, kind=None)}
    writes = {"out": Port(any_arrays=True, kind=None, same_arrays_as="in")}

    def step(self, inputs: Inputs) -> Outputs | None:
        msg = _newest(inputs["in"])
        if msg is None:
            return None
        return {"out": Out(msg.arrays, msg.meta)}


class TaggedPassThrough(PassThrough):
    """A pass-through that marks its outputs `{"tagged": True}`: a second implementation to swap in."""

    def step(self, inputs: Inputs) -> Outputs | None:
        msg = _newest(inputs["in"])
        if msg is None:
            return None
        meta = dict(msg.meta) if isinstance(msg.meta, dict) else {}
        meta["tagged"] = True
        return {"out": Out(msg.arrays, meta)}


class WarmupParams(StageParams):
    load_s: float = Field(default=1.0, ge=0)


class WarmupPassThrough(TaggedPassThrough):
    """A tagging pass-through whose setup takes `load_s` seconds: a stand-in for loading a model,
    to show that a hot swap hides the load."""

    Params = WarmupParams

    def setup(self, ctx: StageContext) -> None:
        time.sleep(ctx.params.load_s)


class SlowParams(StageParams):
    work_ms: float = Field(default=100.0, ge=0)
    mode: Literal["sleep", "spin"] = "sleep"


class Slow(PassThrough):
    """A pass-through that takes `work_ms` per step: a stand-in for a slow model. `sleep` models a
    model served elsewhere (GPU, server); `spin` one that burns this CPU."""

    Params = SlowParams

    def step(self, inputs: Inputs) -> Outputs | None:
        p = self.ctx.params
        if p.mode == "sleep":
            time.sleep(p.work_ms / 1000)
        else:
            end = time.perf_counter() + p.work_ms / 1000
            while time.perf_counter() < end:
                pass
        return super().step(inputs)


class LatencyProbe(Stage):
    """The end of a chain: publishes, per frame, microseconds since the source stamped it."""

    reads = {"in": Port(any_arrays=True, kind=None)}
    writes = {"latency": Port(arrays={"e2e_us": Array("float64", (1,))}, kind=None)}

    def step(self, inputs: Inputs) -> Outputs | None:
        now = self.ctx.now_ns()
        msg = _newest(inputs["in"])
        if msg is None or not isinstance(msg.meta, dict) or "origin_ns" not in msg.meta:
            return None
        e2e = np.array([(now - msg.meta["origin_ns"]) / 1e3])
        return {"latency": Out({"e2e_us": e2e}, {"frame": msg.meta.get("frame")})}
