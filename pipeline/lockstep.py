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
result as inside the full list. One coordinator (this schedule) orders every start and commit;
a stage's steps run where its `StepExec` puts them: in this process (`LocalExec`, one at a time), or
in the stage's own process (`pipeline.lockstep_procs`), where a step whose latency is drawn before it
runs (any model but `measured`) computes while the schedule goes on, and is waited for only at its
commit. A stage's effects on the run (its outputs, its asking for the end, the end of an episode)
take hold at its commit, so both give the same result.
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
    """A stage's step raised (or its process died): the run stops there, its figures kept."""

    def __init__(self, stage: str, exc: BaseException | str):
        super().__init__(f"stage {stage}: {exc if isinstance(exc, str) else f'{type(exc).__name__}: {exc}'}")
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
class StepResult:
    """What the schedule learns of a step once it has run (its outputs stay with whoever ran it)."""

    wall_ns: int
    counts: dict[str, int]  # messages per written channel
    primary_seq: int  # 0: no primary input
    primary_write_ns: int
    no_input: bool  # the stage has a primary port and it held nothing
    finished: str | None  # the stage asked for the run's end (`ctx.finish`)
    running: bool | None  # an episode source: is its episode still on


class StepExec(Protocol):
    """Where a lane's steps run: `begin` returns once the step has read its inputs."""

    def begin(self, t: int, steps: int, missed: int) -> None: ...

    def result(self) -> StepResult: ...

    def commit(self, commit_ns: int) -> int: ...


@dataclass
class Pending:
    start_ns: int
    commit_ns: int | None  # None: the latency is the step's wall time, known once it has run
    step: int  # the lane's step index (the latency draw's key)
    missed: int
    result: StepResult | None = None
    flags: int = 0


@dataclass
class Lane:
    """One stage's place in the schedule."""

    name: str
    decl: StageDecl
    exec: StepExec
    model: LatencyModel
    own_latency: bool  # the stage models its work's latency itself (the VLM: per request)
    ticker: VirtualTicker | None
    trigger_channel: str | None
    pending: Pending | None = None
    seen: int = 0  # commits to the trigger channel when it last started
    last_start: int = -1
    steps: int = 0
    missed_reported: int = 0
    finished: str | None = None  # as of its last commit
    running: bool | None = None  # an episode source's episode, as of its last commit

    @property
    def budget_ns(self) -> int:
        return int(self.decl.budget_ms * 1e6)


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
        for lane in self.lanes:  # steps whose latency is their wall time: wait for them (together)
            if lane.pending is not None and lane.pending.commit_ns is None:
                self._resolve(lane)
        times = []
        for lane in self.lanes:
            if lane.pending is not None:
                assert lane.pending.commit_ns is not None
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
        """Start a step at now: it reads its inputs before anything else commits; its latency is drawn
        now unless it is the step's wall time (`measured`: known once it has run)."""
        t = self.now
        lane.last_start = t
        if lane.ticker is not None:
            lane.ticker.take(t)
        if lane.trigger_channel is not None:
            lane.seen = self.commits.get(lane.trigger_channel, 0)
        missed = lane.ticker.missed if lane.ticker is not None else 0
        latency = 0 if lane.own_latency else None if lane.model.measured else lane.model.draw_ns(
            0, self.episode, lane.steps)
        lane.exec.begin(t, lane.steps, missed)
        lane.pending = Pending(t, None if latency is None else t + latency, lane.steps, missed - lane.missed_reported)
        lane.steps += 1
        lane.missed_reported = missed
        if latency == 0:
            self._commit(lane)

    def _resolve(self, lane: Lane) -> None:
        """Wait for the pending step to have run; its commit time and flags."""
        p = lane.pending
        assert p is not None
        if p.result is not None:
            return
        res = p.result = lane.exec.result()
        if p.commit_ns is None:
            p.commit_ns = p.start_ns + lane.model.draw_ns(res.wall_ns, self.episode, p.step)
        if p.commit_ns - p.start_ns > lane.budget_ns:
            p.flags |= FLAG_BUDGET_MISS
        if res.no_input:
            p.flags |= FLAG_NO_INPUT

    def _commit(self, lane: Lane) -> None:
        self._resolve(lane)
        p = lane.pending
        assert p is not None and p.result is not None and p.commit_ns is not None
        lane.pending = None
        res = p.result
        out_seq = lane.exec.commit(p.commit_ns)
        for ch, n in res.counts.items():
            self.commits[ch] = self.commits.get(ch, 0) + n
        lane.finished = lane.finished or res.finished
        if res.running is not None:
            lane.running = res.running
        rec = self.records[lane.name]
        o = self.offset_ns - ORIGIN_NS
        stamp = res.primary_write_ns + o if res.primary_seq else 0
        rec.spans.append([p.start_ns + o, p.commit_ns + o, res.primary_seq, stamp, out_seq, p.flags, p.missed, 0])
        rec.wall_ns.append(res.wall_ns)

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


class StageWorker:
    """One stage's steps on one episode's channels: inputs read at the start, the outputs checked and
    held, published at the commit with the commit's stamp (and chained into the stage's digest)."""

    def __init__(self, name: str, decl: StageDecl, stage: Stage, readers: dict, writers: dict,
                 clock: VirtualClock, record: StageRecord):
        self.name = name
        self.stage = stage
        self.clock = clock
        self.record = record
        self.runner = StageRunner(name, decl, stage, readers, writers, SpanRecorder(None, 0))
        self.runner.borrow = False  # outputs are held until their commit: inputs must be copies
        self.runner.ticker = None
        self.source = isinstance(stage, EpisodeSource)
        self.loop = {"steps": 0, "missed_ticks": 0}
        stage.ctx.loop_stats = lambda: dict(self.loop)
        self._inputs: Any = None
        self._primary: Received | None = None
        self._checked: dict[str, list] = {}
        self._w0 = 0

    def read(self, t: int, steps: int, missed: int) -> None:
        self.clock.now = t
        self.loop = {"steps": steps, "missed_ticks": missed}
        self._w0 = time.monotonic_ns()
        self._inputs, self._primary, _ = self.runner.read_inputs()

    def step(self) -> StepResult:
        r = self.runner
        self._checked = r.check_outputs(self.stage.step(self._inputs))
        wall = time.monotonic_ns() - self._w0
        self._inputs = None
        counts = {r.decl.writes[port]: len(msgs) for port, msgs in self._checked.items() if msgs}
        pr = self._primary
        return StepResult(wall, counts, pr.seq if pr is not None else 0, pr.write_ns if pr is not None else 0,
                          pr is None and r.primary is not None, self.stage.ctx.finished,
                          self.stage.episode_running() if self.source else None)

    def commit(self, commit_ns: int) -> int:
        for port, msgs in self._checked.items():
            if msgs:
                self.record.chain(port, commit_ns - ORIGIN_NS, msgs)
        out_seq = self.runner.publish(None, self._primary, stamp_ns=commit_ns, checked=self._checked)
        self._checked, self._primary = {}, None
        return out_seq


class LocalExec:
    """A lane's steps in this process: `begin` runs the whole step."""

    def __init__(self, worker: StageWorker):
        self.worker = worker
        self._result: StepResult | None = None

    def begin(self, t: int, steps: int, missed: int) -> None:
        try:
            self.worker.read(t, steps, missed)
            self._result = self.worker.step()
        except (KeyboardInterrupt, UserError):
            raise
        except Exception as exc:
            raise StageFailed(self.worker.name, exc) from exc

    def result(self) -> StepResult:
        assert self._result is not None
        res, self._result = self._result, None
        return res

    def commit(self, commit_ns: int) -> int:
        return self.worker.commit(commit_ns)


def attach_stage(graph: Graph, name: str, resolved: Resolved, run_id: str, run_dir: Path | None,
                 kept: Stage | None, clock: VirtualClock, model: LatencyModel, record: StageRecord,
                 attached: list[Channel]) -> StageWorker:
    """A stage on one episode's channels (`run_id`'s): a fresh instance, or `kept` (the episode source)
    bound to this episode's clock. The channels it attached are appended to `attached`."""
    readers, writers = attach_readers(run_id, graph, name), attach_writers(run_id, graph, name)
    attached += [*readers.values(), *writers.values()]
    if kept is None:
        ctx = make_context(graph, name, resolved, run_id, run_dir)
        ctx.clock_ns, ctx.latency = clock, model
        stage = set_up(resolved, ctx)
    else:
        stage = kept
        stage.ctx.clock_ns, stage.ctx.latency = clock, model
    return StageWorker(name, graph.stages[name], stage, readers, writers, clock, record)


def make_lane(graph: Graph, name: str, cls: type[Stage], model: LatencyModel, exec_: StepExec) -> Lane:
    decl = graph.stages[name]
    ticker = VirtualTicker(decl.rate_hz, ORIGIN_NS) if decl.rate_hz else None
    trig = decl.reads.get(decl.trigger) if decl.trigger else None
    return Lane(name, decl, exec_, model, cls.own_latency, ticker, trig,
                running=True if issubclass(cls, EpisodeSource) else None)


class Segment:
    """One episode's pipeline in this process: fresh channels and stage instances, the source reused."""

    def __init__(self, graph: Graph, impls: dict[str, Resolved], run_id: str, run_dir: Path | None,
                 kept: dict[str, Stage], models: dict[str, LatencyModel], records: dict[str, StageRecord]):
        self.channels: dict[str, Channel] = {}
        self.attached: list[Channel] = []
        self.workers: dict[str, StageWorker] = {}
        self.fresh: dict[str, Stage] = {}
        self.lanes: list[Lane] = []
        self.clock = VirtualClock()
        try:
            self.channels = create_graph_channels(run_id, graph)
            for name in topological_order(graph):
                w = attach_stage(graph, name, impls[name], run_id, run_dir, kept.get(name), self.clock,
                                 models[name], records[name], self.attached)
                self.workers[name] = w
                if name not in kept:
                    self.fresh[name] = w.stage
                self.lanes.append(make_lane(graph, name, impls[name].cls, models[name], LocalExec(w)))
        except BaseException:
            self.close()
            raise

    def drops(self) -> dict[str, int]:
        return {n: w.runner.reader_drops() for n, w in self.workers.items()}

    def close(self) -> None:
        for stage in self.fresh.values():
            stage.teardown()
        self.fresh = {}
        for ch in self.attached:
            ch.close()
        self.attached = []
        close_and_unlink(self.channels.values())
        self.channels = {}


def empty_spans() -> np.ndarray:
    return np.zeros((0, len(SPAN_FIELDS)), np.int64)
