"""The lockstep clock: a graph run in virtual time, with a latency model per stage.

The rule (the seed paper's real-time mode, section III-C): a command computed from the observation
at t_i that took d_i to compute applies at the first sim step after t_i + d_i. Here every stage obeys
it: a step that starts at virtual time s reads what was committed by s, runs for real (its wall time
does not matter), and its outputs are committed at s + L, L drawn from the stage's latency model
(`pipeline.latency`; by default the step's own wall time, so a run without models replays this
machine). The stage is busy until then. A timer stage ticks at origin + k * 10^9 // rate with the
wall-clock Ticker's missed-tick arithmetic; a triggered stage starts at the first commit to its
trigger after it is free (exactly "the newest frame when free"). The sim is a timer with L = 0.

At one instant, commits come first (in the graph's data order), then starts (in data order,
repeated while a zero-latency step commits something new; a stage starts at most once an instant).
Every timestamp a stage sees (`Received.write_ns`, `ctx.now_ns()`) is virtual.

Episodes: the stage that owns them (the sim: `EpisodeSource`) persists; every other stage, every
channel and virtual time start afresh for each episode, so an episode run alone gives the same
result as inside the full list. One process runs the whole schedule (the order of starts and
commits is the coordinator's, not the OS's); stages run one at a time.
"""

from __future__ import annotations

import hashlib
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import msgpack
import numpy as np

from pipeline.channels import Channel, attach_readers, attach_writers, close_and_unlink, create_graph_channels
from pipeline.checks import Resolved, topological_order
from pipeline.context import make_context, set_up
from pipeline.errors import UserError
from pipeline.graph import Graph, StageDecl
from pipeline.internal import FLAG_BUDGET_MISS, FLAG_NO_INPUT, SPAN_FIELDS
from pipeline.latency import LatencyModel
from pipeline.runner import StageRunner
from pipeline.stage import Received, Stage
from pipeline.timer import VirtualTicker
from pipeline.tracing import SpanRecorder

ORIGIN_NS = 10**9  # an episode's virtual time starts at 1 s: no stamp is ever 0 ("none yet")


class StageFailed(RuntimeError):
    """A stage's step raised: the run stops there (one process runs them all), its figures kept."""

    def __init__(self, stage: str, exc: BaseException):
        super().__init__(f"stage {stage}: {type(exc).__name__}: {exc}")
        self.stage = stage


@runtime_checkable
class EpisodeSource(Protocol):
    """A stage that owns the run's episodes (the sim); lockstep runs them one at a time."""

    def episode_count(self) -> int: ...

    def start_episode(self, i: int) -> None: ...

    def episode_running(self) -> bool: ...


class VirtualClock:
    """The run's time while one episode runs (what `ctx.now_ns()` returns in lockstep)."""

    def __init__(self, now_ns: int = ORIGIN_NS):
        self.now = now_ns

    def __call__(self) -> int:
        return self.now


@dataclass
class Pending:
    start_ns: int
    commit_ns: int
    wall_ns: int
    checked: dict[str, list]
    primary: Received | None
    flags: int
    missed: int


@dataclass
class Lane:
    """One stage's place in the schedule."""

    name: str
    decl: StageDecl
    runner: StageRunner
    model: LatencyModel
    own_latency: bool  # the stage models its work's latency itself (the VLM: per request)
    ticker: VirtualTicker | None
    trigger_channel: str | None
    pending: Pending | None = None
    seen: int = 0  # commits to the trigger channel when it last started
    last_start: int = -1
    steps: int = 0
    missed_reported: int = 0


@dataclass
class StageRecord:
    """What a run keeps of a stage across episodes: spans on the run's timeline, wall times, digest."""

    spans: list[list[int]] = field(default_factory=list)
    wall_ns: list[int] = field(default_factory=list)
    digest: str = ""
    messages: int = 0

    def chain(self, port: str, commit_ns: int, msgs: list) -> None:
        """Extend the digest chain (sha256) with what was published: stamp, port, each array's dtype, shape
        and CRC-32 of its bytes (a map is megabytes: CRC-32 is 7x cheaper than hashing it), the meta."""
        h = hashlib.sha256(self.digest.encode())
        h.update(commit_ns.to_bytes(8, "little", signed=True))
        h.update(port.encode())
        for arrays, meta, _out in msgs:
            for name in sorted(arrays):
                a = np.ascontiguousarray(arrays[name])
                h.update(f"{name}:{a.dtype.str}:{a.shape}:{zlib.crc32(a.reshape(-1).view(np.uint8))}".encode())
            h.update(msgpack.packb(meta, default=str))
            self.messages += 1
        self.digest = h.hexdigest()


class Schedule:
    """The discrete-event loop over one episode's lanes (in data order)."""

    def __init__(self, lanes: list[Lane], clock: VirtualClock, records: dict[str, StageRecord], offset_ns: int,
                 episode: int | str):
        self.lanes = lanes
        self.clock = clock
        self.records = records
        self.offset_ns = offset_ns  # where this episode starts on the run's timeline (the profile's)
        self.episode = episode
        self.commits: dict[str, int] = {}
        self.writers = {ch: lane for lane in lanes for ch in lane.decl.writes.values()}

    @property
    def now(self) -> int:
        return self.clock.now

    # ---- one instant ------------------------------------------------------------------------------
    def next_event(self) -> int | None:
        times = []
        for lane in self.lanes:
            if lane.pending is not None:
                times.append(lane.pending.commit_ns)
            elif lane.ticker is not None:
                times.append(max(lane.ticker.due_ns(), self.now))
            elif self._triggered(lane):  # a stage starts once an instant: a second trigger waits 1 ns
                times.append(self.now + 1 if lane.last_start == self.now else self.now)
        return min(times) if times else None

    def _triggered(self, lane: Lane) -> bool:
        return lane.trigger_channel is not None and self.commits.get(lane.trigger_channel, 0) > lane.seen

    def _due(self, lane: Lane) -> bool:
        if lane.pending is not None or lane.last_start == self.now:
            return False
        if lane.ticker is not None:
            return lane.ticker.due_ns() <= self.now
        return self._triggered(lane)

    def instant(self, t: int) -> None:
        self.clock.now = t
        for lane in self.lanes:
            if lane.pending is not None and lane.pending.commit_ns == t:
                self._commit(lane)
        started = True
        while started:
            started = False
            for lane in self.lanes:
                if self._due(lane):
                    self._start(lane)
                    started = True

    def _start(self, lane: Lane) -> None:
        t = self.now
        lane.last_start = t
        if lane.ticker is not None:
            lane.ticker.take(t)
        if lane.trigger_channel is not None:
            lane.seen = self.commits.get(lane.trigger_channel, 0)
        r = lane.runner
        w0 = time.monotonic_ns()
        try:
            inputs, primary, _ = r.read_inputs()
            outputs = r.stage.step(inputs)
            checked = r.check_outputs(outputs)
        except (KeyboardInterrupt, UserError):
            raise
        except Exception as exc:
            raise StageFailed(lane.name, exc) from exc
        wall = time.monotonic_ns() - w0
        latency = 0 if lane.own_latency else lane.model.draw_ns(wall, self.episode, lane.steps)
        lane.steps += 1
        flags = FLAG_BUDGET_MISS if latency > r.budget_ns else 0
        if primary is None and r.primary is not None:
            flags |= FLAG_NO_INPUT
        missed = lane.ticker.missed if lane.ticker is not None else 0
        lane.pending = Pending(t, t + latency, wall, checked, primary, flags, missed - lane.missed_reported)
        lane.missed_reported = missed
        r.stats.steps += 1
        if flags & FLAG_BUDGET_MISS:
            r.stats.budget_misses += 1
        if latency == 0:
            self._commit(lane)

    def _commit(self, lane: Lane) -> None:
        p = lane.pending
        assert p is not None
        lane.pending = None
        rec = self.records[lane.name]
        for port, msgs in p.checked.items():
            if msgs:
                rec.chain(port, p.commit_ns - ORIGIN_NS, msgs)
        out_seq = lane.runner.publish(None, p.primary, stamp_ns=p.commit_ns, checked=p.checked)
        for port, msgs in p.checked.items():
            ch = lane.decl.writes[port]
            self.commits[ch] = self.commits.get(ch, 0) + len(msgs)
        o = self.offset_ns - ORIGIN_NS
        stamp = p.primary.write_ns + o if p.primary is not None else 0
        rec.spans.append([p.start_ns + o, p.commit_ns + o, p.primary.seq if p.primary else 0, stamp, out_seq,
                          p.flags, p.missed, 0])
        rec.wall_ns.append(p.wall_ns)

    # ---- the loop ---------------------------------------------------------------------------------
    def run(self, done: Callable[[], bool], until_ns: int | None = None) -> str:
        """Run instants until `done()` (checked after each), `until_ns`, or nothing is left to happen."""
        while True:
            t = self.next_event()
            if t is None:
                return "idle"
            if until_ns is not None and t > until_ns:
                self.clock.now = until_ns
                return "duration"
            self.instant(t)
            if done():
                return "done"

    def drain(self) -> None:
        """Commit what is still in flight at the episode's end (its spans count; its messages go nowhere)."""
        for lane in self.lanes:
            if lane.pending is not None:
                self._commit(lane)


class Segment:
    """One episode's pipeline: fresh channels and stage instances, the episode source reused."""

    def __init__(self, graph: Graph, impls: dict[str, Resolved], run_id: str, run_dir: Path | None,
                 kept: dict[str, Stage], models: dict[str, LatencyModel]):
        self.channels: dict[str, Channel] = {}
        self.attached: list[Channel] = []
        self.fresh: dict[str, Stage] = {}
        self.lanes: list[Lane] = []
        self.clock = VirtualClock()
        try:
            self.channels = create_graph_channels(run_id, graph)
            for name in topological_order(graph):
                decl = graph.stages[name]
                readers, writers = attach_readers(run_id, graph, name), attach_writers(run_id, graph, name)
                self.attached += [*readers.values(), *writers.values()]
                stage = kept.get(name)
                if stage is None:
                    ctx = make_context(graph, name, impls[name], run_id, run_dir)
                    self._bind(ctx, models[name])
                    stage = set_up(impls[name], ctx)
                    self.fresh[name] = stage
                else:
                    self._bind(stage.ctx, models[name])
                runner = StageRunner(name, decl, stage, readers, writers, SpanRecorder(None, 0))
                runner.borrow = False  # outputs are held until their commit: inputs must be copies
                ticker = VirtualTicker(decl.rate_hz, ORIGIN_NS) if decl.rate_hz else None
                runner.ticker = None
                trig = decl.reads.get(decl.trigger) if decl.trigger else None
                self.lanes.append(Lane(name, decl, runner, models[name], type(stage).own_latency,
                                       ticker, trig))
                if ticker is not None:
                    stage.ctx.loop_stats = _loop_stats(runner, ticker)
        except BaseException:
            self.close()
            raise

    def _bind(self, ctx: Any, model: LatencyModel) -> None:
        ctx.clock_ns = self.clock
        ctx.latency = model

    def schedule(self, records: dict[str, StageRecord], offset_ns: int, episode: int | str) -> Schedule:
        return Schedule(self.lanes, self.clock, records, offset_ns, episode)

    def close(self) -> None:
        for stage in self.fresh.values():
            stage.teardown()
        self.fresh = {}
        for ch in self.attached:
            ch.close()
        self.attached = []
        close_and_unlink(self.channels.values())
        self.channels = {}


def _loop_stats(runner: StageRunner, ticker: VirtualTicker) -> Callable[[], dict[str, int]]:
    return lambda: {"steps": runner.stats.steps, "missed_ticks": ticker.missed}


def empty_spans() -> np.ndarray:
    return np.zeros((0, len(SPAN_FIELDS)), np.int64)
