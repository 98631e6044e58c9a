"""FailAfter: a stage that fails on purpose, to exercise restart policies."""

from __future__ import annotations

import os
from typing import Literal

from pydantic import Field

from pipeline.stage import Inputs, Outputs, StageContext, StageParams
from stages.toy.relay import PassThrough


class FailAfterParams(StageParams):
    steps: int = Field(default=10, ge=0)
    how: Literal["raise", "exit"] = "raise"


class FailAfter(PassThrough):
    """Forwards like PassThrough, then fails at step `steps` by raising or by `os._exit(3)`."""

    Params = FailAfterParams

    def setup(self, ctx: StageContext) -> None:
        self.count = 0

    def step(self, inputs: Inputs) -> Outputs | None:
        self.count += 1
        if self.count > self.ctx.params.steps:
            if self.ctx.params.how == "exit":
                os._exit(3)
            raise RuntimeError(f"FailAfter: failing on purpose at step {self.count}")
        return super().step(inputs)
