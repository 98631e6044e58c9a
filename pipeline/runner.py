"""The stage loop: timer or trigger, inputs, `step`, publishing, budget accounting, spans, heartbeat.

The same runner drives a stage in its own process (pipeline.stage_process) and in the
single-process runner (pipeline.local), so what is tested in one is what runs in the other.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from contextlib import ExitStack
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError

from pipeline.graph import StageDecl
from pipeline.internal import FLAG_BUDGET_MISS, FLAG_NO_INPUT
from pipeline.ports import Port
from pipeline.stage import Inputs, Out, Outputs, Received, Stage
from pipeline.timer import Ticker
from pipeline.tracing import SpanRecorder
from shm import Borrowed, Loan, Message, Ring, RingFullTimeout, Slot

log = logging.getLogger("rtnav.runner")

POLL_S = 0.05  # how often a waiting stage looks at its control channel and heartbeats
HEARTBEAT_S = 0.1
BLOCK_TIMEOUT_S = 0.5  # the longest a stage waits on a full `block` ring before dropping its output


class StageError(RuntimeError):
    """A stage broke the contract (wrote a channel it does not declare, returned a wrong type)."""


@dataclass
class RunnerStats:
    steps: int = 0
    budget_misses: int = 0
    publish_timeouts: int = 0
    torn_inputs: int = 0  # borrow mode: steps whose inputs the writer overwrote meanwhile
    bad_inputs: int = 0  # messages whose meta did not fit the port's schema (the producer's fault): skipped
    first_out_ns: int = 0
    last_out_ns: int = 0


def _error_path(exc: ValidationError) -> str:
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"])
    return f"{where + ': ' if where else ''}{err['msg']}"


def dump_meta(port: Port | None, meta: Any, where: str) -> Any:
    """The plain (msgpack-able) meta of an output, checked against the port's schema."""
    schema = port.meta if port is not None else None
    if isinstance(meta, BaseModel):
        if schema is not None and not isinstance(meta, schema):
            raise StageError(f"{where}: meta is a {type(meta).__name__}, the port carries {schema.__name__}")
        return meta.model_dump(mode="json")
    if schema is None:
        return meta
    try:
        return schema.model_validate(meta).model_dump(mode="json")
    except ValidationError as exc:
        raise StageError(f"{where}: meta {_error_path(exc)}") from None


class StageRunner:
    def __init__(self, name: str, decl: StageDecl, stage: Stage, readers: dict[str, Slot | Ring],
                 writers: dict[str, Slot | Ring], recorder: SpanRecorder,
                 heartbeat: Callable[[StageRunner], None] | None = None):
        self.name = name
        self.decl = decl
        self.stage = stage
        self.readers = readers
        self.writers = writers
        self.recorder = recorder
        self.heartbeat_fn = heartbeat
        self.primary = decl.trigger or next(iter(decl.reads), None)
        ctx = getattr(stage, "ctx", None)
        self.in_ports, self.out_ports = (type(stage).ports(ctx.params) if ctx is not None
                                         else (type(stage).reads, type(stage).writes))
        self._where = {p: f"stage {name!r}: port {p!r} (channel {ch!r})"
                       for p, ch in (*decl.reads.items(), *decl.writes.items())}
        self.budget_ns = int(decl.budget_ms * 1e6)
        self.stats = RunnerStats()
        self.ticker = Ticker(decl.rate_hz) if decl.rate_hz else None
        self.borrow = decl.inputs == "borrow"
        self._cache: dict[str, Received] = {}
        self._seen: dict[str, int] = {}
        self._warned: set[str] = set()
        self._last_trigger_seq = 0
        self._last_heartbeat = 0.0
        self._missed_reported = 0
        if ctx is not None:  # what a stage may report of its own loop (the sim: its missed ticks)
            ctx.loop_stats = lambda: {"steps": self.stats.steps, "missed_ticks": self.missed_ticks}

    # ---- inputs and outputs ----------------------------------------------------------------------
    def _received(self, port: str, m: Message | Borrowed) -> Received | None:
        """The message with its meta parsed into the port's schema; None (counted, logged once per port)
        if it does not fit: a producer's broken message must not take its consumers down."""
        decl = self.in_ports.get(port)
        meta = m.meta
        if decl is not None and decl.meta is not None:
            try:
                meta = decl.meta.model_validate(meta)
            except ValidationError as exc:
                self.stats.bad_inputs += 1
                if port not in self._warned:
                    self._warned.add(port)
                    log.warning("%s: skipping a message whose meta does not fit %s: %s", self._where[port],
                                decl.meta.__name__, _error_path(exc))
                return None
        return Received(m.seq, m.write_ns, m.sim_time, m.frame_id, meta, m.arrays)

    def read_inputs(self, trigger_msgs: list[Message] | None = None,
                    stack: ExitStack | None = None) -> tuple[Inputs, Received | None, list[Borrowed]]:
        """Per read port: the newest message of a slot (copied, or borrowed into `stack`), the new
        messages of a ring; metas parsed into the ports' schemas."""
        inputs: Inputs = {}
        borrows: list[Borrowed] = []
        for port, r in self.readers.items():
            if isinstance(r, Ring):
                msgs = list(trigger_msgs) if trigger_msgs and port == self.decl.trigger else []
                while len(msgs) < r.depth and (m := r.read()) is not None:
                    msgs.append(m)
                inputs[port] = [got for m in msgs if (got := self._received(port, m)) is not None]
            elif self.borrow and stack is not None:
                b = stack.enter_context(r.borrow())
                if b is not None:
                    borrows.append(b)
                inputs[port] = self._received(port, b) if b is not None else None
            else:
                cached = self._cache.get(port)
                seq = r.latest_seq()
                if seq != self._seen.get(port):  # copy (and parse) only what is new
                    m = r.read()
                    if m is not None:
                        self._seen[port] = m.seq
                        parsed = self._received(port, m)
                        if parsed is not None:
                            self._cache[port] = cached = parsed
                inputs[port] = cached
        primary = inputs.get(self.primary) if self.primary else None
        if isinstance(primary, list):
            primary = primary[-1] if primary else None
        return inputs, primary, borrows

    def _messages(self, port: str, out: Any) -> list[tuple[dict[str, np.ndarray], Any, Out]]:
        """The checked (arrays, meta) of each message a step returned for `port`: one `Out` (or a dict
        of arrays), or for a ring a list of them, written in order."""
        w = self.writers.get(port)
        if w is None:
            raise StageError(f"stage {self.name!r}: step() wrote port {port!r}, which is not one of its "
                             f"mapped write ports {list(self.decl.writes)}")
        if isinstance(out, list) and not isinstance(w, Ring):
            raise StageError(f"{self._where[port]}: step() returned a list of {len(out)} for a slot, which takes "
                             "one Out (only a ring takes several messages in one step)")
        msgs = []
        for o in out if isinstance(out, list) else [out]:
            o = o if isinstance(o, Out) else Out(o)
            msgs.append((w.cells.layout.check_arrays(o.arrays, w.channel),
                         dump_meta(self.out_ports.get(port), o.meta, self._where[port]), o))
        return msgs

    def _fill(self, w: Slot | Ring, checked: dict[str, np.ndarray], meta: Any, out: Out,
              primary: Received | None, stamp_ns: int | None = None) -> Loan | None:
        """A loaned cell holding the message (None: a `block` ring stayed full, counted)."""
        try:
            ln = w.begin_loan(BLOCK_TIMEOUT_S)
        except RingFullTimeout:
            self.stats.publish_timeouts += 1
            return None
        try:
            for name, src in checked.items():
                np.copyto(ln.arrays[name], src, casting="no")
        except BaseException:
            w.abandon_loan(ln)  # a loan taken is committed or given back, whatever happens
            raise
        ln.meta = meta
        ln.stamp_ns = stamp_ns
        ln.sim_time = out.sim_time if out.sim_time is not None else (primary.sim_time if primary else 0.0)
        ln.frame_id = out.frame_id if out.frame_id is not None else (primary.frame_id if primary else 0)
        return ln

    def check_outputs(self, outputs: Outputs | None) -> dict[str, list[tuple[dict[str, np.ndarray], Any, Out]]]:
        """Per written port, its messages checked against the channel and the port's schema."""
        if outputs is None:
            return {}
        if not isinstance(outputs, Mapping):
            raise StageError(f"stage {self.name!r}: step() returned {type(outputs).__name__}, expected a "
                             "dict of port -> Out (a ring port: or a list of Out) or None")
        return {port: self._messages(port, out) for port, out in outputs.items()}

    def publish(self, outputs: Outputs | None, primary: Received | None, borrows: list[Borrowed] = (),
                stamp_ns: int | None = None, checked: dict | None = None) -> int:
        """Write every output into a loaned cell, then commit them all, or none if a borrowed input
        was overwritten meanwhile (what was computed from it may be torn). A ring port's further
        messages (a list) follow, each in turn (a writer holds one loan per channel at a time), from
        copies taken before that check. Returns the first seq. `stamp_ns` (lockstep: the virtual
        commit time) stamps every message; None stamps them when committed."""
        batches = checked if checked is not None else self.check_outputs(outputs)
        if not batches:
            return 0
        later = []  # a ring's second message on: copied now if borrowed inputs may be overwritten meanwhile
        for port, msgs in batches.items():
            for checked, meta, out in msgs[1:]:
                later.append((port, ({k: v.copy() for k, v in checked.items()} if borrows else checked, meta, out)))
        loans: list[tuple[Slot | Ring, Loan]] = []
        full: set[str] = set()  # `block` rings that stayed full: the rest of their burst is not tried
        first_seq = 0
        try:
            for port, msgs in batches.items():
                if msgs:
                    w = self.writers[port]
                    ln = self._fill(w, *msgs[0], primary, stamp_ns)
                    if ln is not None:
                        loans.append((w, ln))
                    else:
                        full.add(port)
            if borrows and not all(b.still_valid() for b in borrows):
                self.stats.torn_inputs += 1
                return 0  # the loans are abandoned below
            while loans:
                w, ln = loans.pop(0)
                seq = w.commit_loan(ln)
                first_seq = first_seq or seq
            for port, msg in later:
                if port in full:
                    self.stats.publish_timeouts += 1
                    continue
                w = self.writers[port]
                ln = self._fill(w, *msg, primary, stamp_ns)
                if ln is None:
                    full.add(port)
                    continue
                seq = w.commit_loan(ln)
                first_seq = first_seq or seq
        finally:
            for w, ln in loans:
                w.abandon_loan(ln)
        if first_seq:
            now = time.monotonic_ns() if stamp_ns is None else stamp_ns
            self.stats.first_out_ns = self.stats.first_out_ns or now
            self.stats.last_out_ns = now
        return first_seq

    # ---- one step --------------------------------------------------------------------------------
    def step_once(self, trigger_msgs: list[Message] | None = None) -> None:
        t0 = time.monotonic_ns()
        with ExitStack() as stack:
            inputs, primary, borrows = self.read_inputs(trigger_msgs, stack)
            outputs = self.stage.step(inputs)
            out_seq = self.publish(outputs, primary, borrows)
        t1 = time.monotonic_ns()
        flags = 0
        if t1 - t0 > self.budget_ns:
            flags |= FLAG_BUDGET_MISS
            self.stats.budget_misses += 1
        if primary is None and self.primary is not None:
            flags |= FLAG_NO_INPUT
        self.stats.steps += 1
        missed = self.ticker.missed if self.ticker else 0
        self.recorder.record(t0, t1, primary.seq if primary else 0, primary.write_ns if primary else 0,
                             out_seq, flags, missed - self._missed_reported)
        self._missed_reported = missed
        if primary is not None:
            self._last_trigger_seq = max(self._last_trigger_seq, primary.seq)

    def wait_and_step(self) -> bool:
        """Wait (at most POLL_S) for the next tick or trigger and step; False if nothing was due."""
        if self.ticker is not None:
            if not self.ticker.wait(POLL_S):
                return False
            self.step_once()
            return True
        r = self.readers[self.decl.trigger]  # type: ignore[index]
        if isinstance(r, Ring):
            m = r.read(timeout=POLL_S)
            if m is None:
                return False
            self.step_once([m])
            return True
        if not r.wait(self._last_trigger_seq, POLL_S):
            return False
        self.step_once()
        return True

    def tick_housekeeping(self) -> None:
        self.recorder.maybe_flush()
        now = time.monotonic()
        if self.heartbeat_fn is not None and now - self._last_heartbeat >= HEARTBEAT_S:
            self._last_heartbeat = now
            self.heartbeat_fn(self)

    def run(self, command: Callable[[], str | None]) -> str:
        """Loop until `command()` returns a command (e.g. 'stop' or 'yield'); returns it."""
        if self.ticker is not None:
            self.ticker = Ticker(self.decl.rate_hz)  # type: ignore[arg-type]
        while True:
            cmd = command()
            if cmd is not None:
                self.recorder.flush()
                return cmd
            self.wait_and_step()
            self.tick_housekeeping()

    @property
    def missed_ticks(self) -> int:
        return self.ticker.missed if self.ticker else 0

    def reader_drops(self) -> int:
        return sum(r.drops for r in self.readers.values() if isinstance(r, Ring))
