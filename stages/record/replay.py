"""The replay stage: publishes a recording's raw channels (`stages.record.raw`) into a graph.

`python -m pipeline replay RUN/run.mcap GRAPH` puts it in place of the recorded channels' writers
(`stages.record.transform.with_replay`). Each message goes out with the arrays, meta, sim time and
frame id it was recorded with, byte for byte; its `write_ns` and `seq` are the replay's own (the
runner stamps each message when it commits it, so `now - write_ns` still means the age of what a
consumer reads, and the sequence has no gaps where the recorder had missed messages).

Timing (`speed`): `recorded` publishes each message when as much time has passed since the first
as had passed at the recording (its recorded `write_ns`, the transport's commit stamp), a number
scales that (2: twice as fast), `fast` does not wait. In every case the messages go out in their
recorded order, at most one a step for a slot channel (a slot keeps only its newest message, so two
in one step would lose one) and all that are due for a ring. So `fast` is one message per slot
channel per step of this stage's timer (`rate_hz` in the graph, 200 by default): the transport has
no back-pressure on a slot, so a consumer slower than that sees only the newest message, as it
would live from a writer that fast. The stage ends the run `linger_s` (1 s) after the last message.

Every time here is the run's (`ctx.now_ns()`), so under `--clock lockstep` the recording is paced in
virtual time: the stage is a timer whose steps take no virtual time (`lockstep_latency_ms = 0`, as the
sim), so a message goes out at the first tick of its timer (5 ms apart at 200 Hz) at or after its
recorded time, measured from the recording's first message, which goes out at the episode's start
(1 s). What the consumers make of it then depends on their latency models only, not on this machine:
two lockstep replays of a recording through consumers whose latency is drawn (any model but
`measured`) publish the same messages at the same virtual times.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Literal

from pydantic import BaseModel, Field

from pipeline.ports import Port
from pipeline.stage import Column, Inputs, Out, Outputs, Stage, StageContext, StageParams
from shm.cell import Message
from stages.record.recording import Recording

COLUMNS = [Column("replay_messages", "replayed", "d"), Column("replay_late_ms_max", "late max ms", ".1f")]
RESULTS_EVERY_NS = 10**9


class ReplayedChannel(BaseModel):
    kind: Literal["slot", "ring"]  # the graph's kind for it


class ReplayParams(StageParams):
    path: str  # the MCAP file
    channels: dict[str, ReplayedChannel] = Field(min_length=1)  # a write port per channel, named like it
    speed: Literal["recorded", "fast"] | float = "recorded"
    linger_s: float = Field(default=1.0, ge=0)  # after the last message, before ending the run: consumers take it

    def factor(self) -> float | None:
        """Recorded time per replay time; None: as fast as the steps go."""
        if self.speed == "fast":
            return None
        return 1.0 if self.speed == "recorded" else float(self.speed)


class Replay(Stage):
    Params = ReplayParams
    lockstep_latency_ms = 0.0  # a message is published at the tick it is due, as recorded

    @classmethod
    def ports(cls, params: BaseModel) -> tuple[dict[str, Port], dict[str, Port]]:
        return {}, {ch: Port(any_arrays=True, kind=None) for ch in params.channels}

    @classmethod
    def check(cls, params: BaseModel) -> None:
        if isinstance(params.speed, float) and params.speed <= 0:
            raise ValueError(f"speed {params.speed:g}: expected recorded, fast or a positive factor")

    def setup(self, ctx: StageContext) -> None:
        self.recording = Recording(ctx.params.path)
        self.stream: Iterator[tuple[str, Message]] = self.recording.messages(list(ctx.params.channels))
        self.pending = next(self.stream, None)
        self.factor = ctx.params.factor()
        self.start_ns: int | None = None
        self.first_ns = self.pending[1].write_ns if self.pending else 0
        self.sent = 0
        self.late_ms_max = 0.0
        self._results_at: int | None = None
        self.ended_ns: int | None = None

    def _due_ns(self, m: Message) -> int:
        return self.start_ns + int((m.write_ns - self.first_ns) / self.factor)  # type: ignore[operator]

    def step(self, inputs: Inputs) -> Outputs | None:
        now = self.ctx.now_ns()
        if self.start_ns is None:
            self.start_ns = now
        out: dict[str, Out | list[Out]] = {}
        kinds = self.ctx.params.channels
        while self.pending is not None:
            channel, m = self.pending
            ring = kinds[channel].kind == "ring"
            if channel in out and not ring:
                break  # the next step takes it: a slot holds one message
            if self.factor is not None:
                due = self._due_ns(m)
                if due > now:
                    break
                self.late_ms_max = max(self.late_ms_max, (now - due) / 1e6)
            msg = Out(m.arrays, m.meta, sim_time=m.sim_time, frame_id=m.frame_id)
            if ring:
                out.setdefault(channel, []).append(msg)  # type: ignore[union-attr]
            else:
                out[channel] = msg
            self.sent += 1
            self.pending = next(self.stream, None)
        if self.pending is None or self._results_at is None or now - self._results_at >= RESULTS_EVERY_NS:
            self._results_at = now
            self._write_results()
        if self.pending is None:
            self.ended_ns = self.ended_ns or now
            if now - self.ended_ns >= self.ctx.params.linger_s * 1e9:
                self.ctx.finish(f"end of the recording ({self.sent} messages replayed)")
        return out or None

    def _write_results(self) -> None:
        self.ctx.write_results({"replay_file": str(self.recording.path), "replay_messages": self.sent,
                                "replay_late_ms_max": self.late_ms_max}, COLUMNS)

    def teardown(self) -> None:
        rec = getattr(self, "recording", None)
        if rec is not None:
            rec.close()
