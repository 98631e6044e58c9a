"""PassThrough, Slow and LatencyProbe: stages that forward what they read."""

from __future__ import annotations

import time
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pipeline.stage import Inputs, Out, Outputs, Stage, StageContext
from shm import Message, MessageSpec


def _newest(inputs: Inputs) -> Message | None:
    value = next(iter(inputs.values()), None)
    if isinstance(value, list):
        return value[-1] if value else None
    return value


class PassThrough(Stage):
    """Forwards its one input to its one output unchanged (same arrays, same metadata)."""

    @classmethod
    def check_channels(cls, reads: dict[str, MessageSpec], writes: dict[str, MessageSpec],
                       params: BaseModel) -> None:
        if len(reads) != 1 or len(writes) != 1:
            raise ValueError("PassThrough reads one channel and writes one channel")
        (rname, rspec), (wname, wspec) = next(iter(reads.items())), next(iter(writes.items()))
        if rspec.arrays != wspec.arrays:
            raise ValueError(f"PassThrough needs the same arrays in {rname!r} and {wname!r}")

    def setup(self, ctx: StageContext) -> None:
        super().setup(ctx)
        self.out_channel = next(iter(ctx.writes))

    def step(self, inputs: Inputs) -> Outputs | None:
        msg = _newest(inputs)
        if msg is None:
            return None
        return {self.out_channel: Out(msg.arrays, msg.meta)}


class TaggedPassThrough(PassThrough):
    """A pass-through that marks its outputs `{"tagged": True}`: a second implementation to swap in."""

    def step(self, inputs: Inputs) -> Outputs | None:
        msg = _newest(inputs)
        if msg is None:
            return None
        meta = dict(msg.meta) if isinstance(msg.meta, dict) else {}
        meta["tagged"] = True
        return {self.out_channel: Out(msg.arrays, meta)}


class WarmupParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    load_s: float = Field(default=1.0, ge=0)


class WarmupPassThrough(TaggedPassThrough):
    """A tagging pass-through whose setup takes `load_s` seconds: a stand-in for loading a model,
    to show that a hot swap hides the load."""

    Params = WarmupParams

    def setup(self, ctx: StageContext) -> None:
        super().setup(ctx)
        time.sleep(ctx.params.load_s)


class SlowParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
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

    @classmethod
    def check_channels(cls, reads: dict[str, MessageSpec], writes: dict[str, MessageSpec],
                       params: BaseModel) -> None:
        if len(writes) != 1:
            raise ValueError("LatencyProbe writes one channel")
        spec = next(iter(writes.values()))
        if [(a.name, a.dtype, a.shape) for a in spec.arrays] != [("e2e_us", "<f8", (1,))]:
            raise ValueError("LatencyProbe's channel must hold one array e2e_us: float64 [1]")

    def setup(self, ctx: StageContext) -> None:
        super().setup(ctx)
        self.out_channel = next(iter(ctx.writes))

    def step(self, inputs: Inputs) -> Outputs | None:
        now = time.monotonic_ns()
        msg = _newest(inputs)
        if msg is None or not isinstance(msg.meta, dict) or "origin_ns" not in msg.meta:
            return None
        e2e = np.array([(now - msg.meta["origin_ns"]) / 1e3])
        return {self.out_channel: Out({"e2e_us": e2e}, {"frame": msg.meta.get("frame")})}
