"""The stage contract: ports and params on the class; `setup(ctx)`, `step(inputs) -> outputs`, `teardown()`.

    class Scale(Stage):
        reads = {"x": Port(arrays={"v": Array("float64", ("N",))})}
        writes = {"y": Port(arrays={"v": Array("float64", ("N",))})}

        class Params(StageParams):
            factor: float = 2.0

        def step(self, inputs):
            x = inputs["x"]
            return None if x is None else {"y": Out({"v": x.arrays["v"] * self.ctx.params.factor})}

The runner owns the loop (timer or trigger), reads the inputs, calls `step`, publishes what it
returns, and accounts for the budget: a stage never sleeps or spins on its own. `self.ctx` is set
before `setup` runs. A stage is testable without any runtime: `Scale.for_test(dims={"N": 3})` builds
it in one line, and `step()` takes plain `Received` messages (`received(...)`).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict

from pipeline.ports import Port
from shm import ArraySpec, MessageSpec


class StageParams(BaseModel):
    """Base of a stage's typed params: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid")



@dataclass
class Out:
    """One message to publish. sim_time and frame_id default to those of the triggering input;
    meta is a dict or the port's schema model."""

    arrays: Mapping[str, np.ndarray] = field(default_factory=dict)
    meta: Any = None
    sim_time: float | None = None
    frame_id: int | None = None


@dataclass
class Received:
    """One message as a stage sees it: meta already parsed into the port's schema (if it has one).
    With `inputs: borrow`, the arrays are read-only views valid only during this step."""

    seq: int
    write_ns: int
    sim_time: float
    frame_id: int
    meta: Any
    arrays: Mapping[str, np.ndarray] = field(default_factory=dict)


def received(arrays: Mapping[str, np.ndarray] | None = None, meta: Any = None, seq: int = 1,
             frame_id: int | None = None, sim_time: float = 0.0) -> Received:
    """A message for a unit test's `step()` call."""
    return Received(seq, time.monotonic_ns(), sim_time, seq if frame_id is None else frame_id, meta,
                    dict(arrays or {}))


# What `step` receives, per read port: a slot's newest message (None before the first), or the
# list of messages a ring delivered since the last step.
Inputs = dict[str, Received | list[Received] | None]
# What it returns, per write port: one message (an Out, or just its arrays); a ring port may take a
# list of them, published in order (a burst: more than the ring's depth overwrites, or blocks, as one by one).
Outputs = dict[str, Out | Mapping[str, np.ndarray] | list[Out | Mapping[str, np.ndarray]]]


@dataclass(frozen=True)
class Column:
    """One figure of a results table: the key in the results, its header, its format."""

    key: str
    header: str
    format: str = ""


@dataclass
class StageContext:
    """What a stage may know about its place in the pipeline. Keys of `reads`/`writes` are its ports."""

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
    run_dir: Path | None = None  # where a stage may write its own files (episodes.jsonl, ...)
    dims: dict[str, int] = field(default_factory=dict)  # shape symbols bound by the graph check
    channels: dict[str, str] = field(default_factory=dict)  # port -> channel name
    finished: str | None = None
    results: dict[str, Any] | None = None  # the last `write_results` document
    progress: dict[str, Any] | None = None  # the last `write_progress` document
    rows: list[tuple[str, dict[str, Any]]] = field(default_factory=list)  # what `write_record` wrote
    loop_stats: Callable[[], dict[str, int]] = field(default=lambda: {"steps": 0, "missed_ticks": 0})
    seed: int = 0  # the graph's seed: keys the stage's random draws (`rng`)
    # the run's clock: the monotonic clock, or under `clock: lockstep` the virtual time of this step
    clock_ns: Callable[[], int] = field(default=time.monotonic_ns)
    latency: Any = None  # lockstep: the stage's pipeline.latency.LatencyModel (for one that models its requests')

    def now_ns(self) -> int:
        """The run's time in ns: every timestamp a stage compares against this (`Received.write_ns`, deadlines)."""
        return self.clock_ns()

    @property
    def lockstep(self) -> bool:
        return self.clock == "lockstep"

    def rng(self, *key: int | str) -> np.random.Generator:
        """A random generator keyed by (seed, stage, *key), e.g. `ctx.rng(episode_id, frame)`: the same key
        gives the same draws in every run, whatever ran before (no shared stream)."""
        from pipeline.latency import keyed_rng

        return keyed_rng(self.seed, self.name, *key)

    def finish(self, reason: str) -> None:
        """Ask for the whole pipeline to stop after this step (e.g. the last episode is done)."""
        self.finished = reason

    def carries(self, port: str, array: str) -> bool:
        """Whether the channel mapped to `port` holds `array` (an optional array is present)."""
        spec = self.reads.get(port) or self.writes.get(port)
        return spec is not None and any(a.name == array for a in spec.arrays)

    def write_results(self, fields: Mapping[str, Any], columns: list[Column] | None = None,
                      warnings: list[str] | None = None) -> None:
        """The results hook: this stage's figures for the run's `summary.json` (merged at the top level),
        the columns `python -m pipeline run` prints of them, and warnings it prints. Written whole to
        `RUN/results/<stage>.json` each call, so a run cut short still has the latest figures."""
        doc = {"stage": self.name, "fields": dict(fields),
               "columns": [c.__dict__ for c in columns or []], "warnings": list(warnings or [])}
        self.results = doc
        self._write_doc("results", doc)

    def write_progress(self, done: int, total: int | None, unit: str = "items",
                       figures: Mapping[str, str] | None = None) -> None:
        """How far the run is, for the progress line `python -m pipeline run` shows on a terminal:
        `done` of `total` `unit`s (e.g. 3 of 30 episodes), with figures to show beside them (label ->
        text, e.g. {"SR": "0.667"}). Written whole to `RUN/progress/<stage>.json` each call."""
        doc = {"done": int(done), "total": None if total is None else int(total), "unit": unit,
               "figures": dict(figures or {})}
        self.progress = doc
        self._write_doc("progress", doc)

    def _write_doc(self, folder_name: str, doc: dict[str, Any]) -> None:
        """`RUN/<folder_name>/<stage>.json`, replaced whole (a reader never sees half of it)."""
        if self.run_dir is None:
            return
        folder = self.run_dir / folder_name
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f".{self.name}.json.tmp"
        tmp.write_text(json.dumps(doc, indent=1))
        tmp.replace(folder / f"{self.name}.json")

    def write_record(self, table: str, key: int | str, fields: Mapping[str, Any]) -> None:
        """One row of a per-item table (e.g. `episodes`, keyed by the episode index) with this stage's
        figures: appended to `RUN/records/<table>/<stage>.jsonl`; at the end of the run every stage's
        rows are joined by key into `RUN/<table>.jsonl`, so each stage reports what it knows."""
        row = {"key": key, **fields}
        self.rows.append((table, row))
        if self.run_dir is None:
            return
        folder = self.run_dir / "records" / table
        folder.mkdir(parents=True, exist_ok=True)
        with open(folder / f"{self.name}.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")

    @classmethod
    def for_test(cls, stage_cls: type[Stage], params: Mapping[str, Any] | BaseModel | None = None,
                 dims: Mapping[str, int] | None = None, *, clock: str = "real", rate_hz: float | None = None,
                 run_dir: Path | None = None, meta_max: int = 65536, name: str = "test") -> StageContext:
        """A context as the runtime would build it, with channel specs made from the stage's ports and
        `dims` (plus those its params bind). Optional arrays are left out; optional ports kept."""
        p = params if isinstance(params, BaseModel) else stage_cls.Params.model_validate(dict(params or {}))
        bound = {**stage_cls.dims(p), **(dims or {})}
        in_ports, out_ports = stage_cls.ports(p)

        def spec(port: Port) -> MessageSpec:
            arrays = tuple(ArraySpec(n, a.dtype, tuple(bound[d] if isinstance(d, str) else d for d in a.shape))
                           for n, a in port.arrays.items() if a.optional is None)
            return MessageSpec(arrays, meta_max=meta_max)

        return cls(name=name, run="test", params=p, clock=clock, rate_hz=rate_hz, budget_ms=1000.0,
                   reads={k: spec(v) for k, v in in_ports.items()},
                   writes={k: spec(v) for k, v in out_ports.items()}, threads=1,
                   log=logging.getLogger(f"rtnav.{name}"), run_dir=run_dir, dims=bound,
                   channels={k: k for k in (*in_ports, *out_ports)})


class Stage:
    """Base class of every stage implementation: `reads`, `writes` and `Params` declare it."""

    Params: ClassVar[type[BaseModel]] = StageParams
    reads: ClassVar[dict[str, Port]] = {}
    writes: ClassVar[dict[str, Port]] = {}
    ctx: StageContext
    # lockstep (pipeline.lockstep): the virtual time a step takes when the graph gives the stage no
    # `latency:` (None: its measured wall time; the sim's 0: the world's tick takes no time)
    lockstep_latency_ms: ClassVar[float | None] = None
    # lockstep: the step commits at once and the stage draws its work's latency itself (the VLM's requests)
    own_latency: ClassVar[bool] = False
    # a reason the stage cannot run in virtual time (it reads the wall clock: a camera, a ROS bridge)
    wall_clock_only: ClassVar[str | None] = None

    @classmethod
    def dims(cls, params: BaseModel) -> dict[str, int]:
        """Shape symbols the params fix (e.g. a camera's H and W); the rest bind from the channels."""
        return {}

    @classmethod
    def ports(cls, params: BaseModel) -> tuple[dict[str, Port], dict[str, Port]]:
        """The (reads, writes) declared for these params: by default the class's own."""
        return cls.reads, cls.writes

    @classmethod
    def latency_from_run(cls, run_dir: Path, stage: str) -> Any:
        """Lockstep `--latency-from RUN` for a stage with `own_latency`: a pipeline.latency.LatencySpec of what
        that run measured of its work (None: keep its own model)."""
        return None

    @classmethod
    def check(cls, params: BaseModel) -> None:
        """Raise ValueError if these params cannot work here (missing weights): refused at graph check."""

    @classmethod
    def for_test(cls, params: Mapping[str, Any] | BaseModel | None = None, dims: Mapping[str, int] | None = None,
                 **kw: Any) -> Stage:
        """The stage, set up with `StageContext.for_test(...)`: one line in a unit test."""
        stage = cls()
        stage.ctx = StageContext.for_test(cls, params, dims, **kw)
        stage.setup(stage.ctx)
        return stage

    def setup(self, ctx: StageContext) -> None:
        """Load models, allocate buffers. `self.ctx` is already set. Runs before the start barrier opens."""

    def step(self, inputs: Inputs) -> Outputs | None:  # pragma: no cover - abstract
        raise NotImplementedError

    def teardown(self) -> None:
        """Release what setup took."""
