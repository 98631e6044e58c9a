"""Burst and Countdown: a stage writing several messages in one step, and one reporting its progress."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from pipeline.ports import Array, Port
from pipeline.stage import Inputs, Out, Outputs, Stage, StageContext, StageParams


class BurstParams(StageParams):
    size: int = Field(default=3, ge=0)  # messages per step


class Burst(Stage):
    """Writes `size` numbered messages to port `out` at each step, as one list (a ring takes them in
    order; mapped to a slot, the list is the stage's error)."""

    Params = BurstParams
    writes = {"out": Port(arrays={"i": Array("int64", (1,))}, kind=None)}

    def setup(self, ctx: StageContext) -> None:
        self.count = 0

    def step(self, inputs: Inputs) -> Outputs:
        burst = []
        for _ in range(self.ctx.params.size):
            self.count += 1
            burst.append(Out({"i": np.array([self.count])}, {"i": self.count}))
        return {"out": burst}


class CountdownParams(StageParams):
    steps: int = Field(default=5, ge=1)


class Countdown(Stage):
    """Counts its steps as progress (`steps` of them, "beats") and ends the run after the last."""

    Params = CountdownParams

    def setup(self, ctx: StageContext) -> None:
        self.count = 0
        ctx.write_progress(0, ctx.params.steps, "beats")

    def step(self, inputs: Inputs) -> Outputs | None:
        self.count += 1
        steps = self.ctx.params.steps
        self.ctx.write_progress(self.count, steps, "beats", {"left": str(steps - self.count)})
        if self.count >= steps:
            self.ctx.finish(f"counted to {self.count}")
        return None
