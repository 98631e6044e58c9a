"""The stage contract: `setup(ctx)`, `step(inputs) -> outputs`, `teardown()`.

The runner owns the loop (timer or trigger), reads the inputs, calls `step`, publishes what it
returns, and accounts for the budget: a stage never sleeps or spins on its own. A stage is testable
without any runtime by calling `step()` with plain inputs.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict

from shm import Message, MessageSpec


class NoParams(BaseModel):
    model_config = ConfigDict(extra="forbid")


@dataclass
class Out:
    """One message to publish. sim_time and frame_id default to those of the triggering input."""

    arrays: Mapping[str, np.ndarray] = field(default_factory=dict)
    meta: Any = None
    sim_time: float | None = None
    frame_id: int | None = None


# What `step` receives: per read channel, the newest message of a slot (None before the first), or
# the list of messages a ring delivered since the last step. With `inputs: borrow` a slot's message
# is a shm.Borrowed (same fields, read-only views into shared memory, valid only during this step).
Inputs = dict[str, Message | list[Message] | None]
Outputs = dict[str, Out | Mapping[str, np.ndarray]]


@dataclass
class StageContext:
    """What a stage may know about its place in the pipeline."""

    name: str
    run: str
    params: BaseModel
    clock: str
    rate_hz: float | None
    budget_ms: float
    reads: dict[str, MessageSpec]
    writes: dict[str, MessageSpec]
    threads: int
    log: logging.Logger
    run_dir: Path | None = None  # where a stage may write its own results (episodes.jsonl, ...)
    run_args: dict[str, Any] = field(default_factory=dict)  # `run --episodes FILE --limit N`
    finished: str | None = None

    @staticmethod
    def now_ns() -> int:
        return time.monotonic_ns()

    def finish(self, reason: str) -> None:
        """Ask for the whole pipeline to stop after this step (e.g. the last episode is done)."""
        self.finished = reason


class Stage:
    """Base class of every stage implementation; `Params` is its typed configuration."""

    Params: ClassVar[type[BaseModel]] = NoParams

    def setup(self, ctx: StageContext) -> None:
        """Load models, allocate buffers. Runs before the stage is counted as started."""
        self.ctx = ctx

    def step(self, inputs: Inputs) -> Outputs | None:  # pragma: no cover - abstract
        raise NotImplementedError

    def teardown(self) -> None:
        """Release what setup took."""

    @classmethod
    def check_channels(cls, reads: dict[str, MessageSpec], writes: dict[str, MessageSpec],
                       params: BaseModel) -> None:
        """Raise ValueError if these channels cannot carry what this stage reads or writes."""
