"""The live view: a stage that reads channels like any other reader and shows them.

`python -m pipeline run GRAPH --view` adds it (`stages.record.transform.add_viewer`) reading every
channel that has a conversion (`stages.record.convert`: the RGB with its detections' boxes, the map
with the frontiers, the goal, the path, the pose) and serves them to the Foxglove app over its
WebSocket protocol on 127.0.0.1 (foxglove-sdk's server, `port`, 8765 by default), beside
`/rtnav/timing` (JSON, once a second: each stage's achieved rate, state and restarts from the
supervisor's `status`). `--view FILE.rrd` saves the same channels as a Rerun recording instead
(`stages.record.rerun_sink`).

It can never stall the pipeline: it runs in its own process on its own timer and writes no channel,
so no writer waits for it (a `block` ring is not viewed); the server sends from its own threads and
drops a slow client's oldest messages (foxglove-sdk's backlog). What it does not show is counted:
messages missed while it was busy (`view_dropped`, gaps in a channel's sequence numbers) and those
it skipped on purpose, newer than `max_hz` allows on their channel (`view_skipped`).
"""

from __future__ import annotations

import json
import threading
import time
from typing import Any

import foxglove
from pydantic import BaseModel, Field

from pipeline.ports import Port
from pipeline.stage import Column, Inputs, Outputs, Stage, StageContext, StageParams
from stages.record.convert import convert
from stages.record.recorder import RecordedChannel
from stages.record.sink import NewMessages, TypedChannels

COLUMNS = [Column("view_messages", "shown", "d"), Column("view_skipped", "skipped", "d"),
           Column("view_dropped", "missed", "d")]
TIMING_SCHEMA = {"type": "object", "additionalProperties": {
    "type": "object", "properties": {"achieved_hz": {"type": ["number", "null"]}, "state": {"type": ["string", "null"]},
                                     "restarts": {"type": "integer"}}}}


class ViewerParams(StageParams):
    channels: dict[str, RecordedChannel] = Field(min_length=1)
    port: int = Field(default=8765, ge=0, le=65535)  # 0: any free port (said in the log and the results)
    rrd: str | None = None  # a Rerun recording to save instead of serving
    max_hz: float = Field(default=10.0, gt=0)  # per channel: newer messages are skipped (counted)
    timing_every_s: float = Field(default=1.0, gt=0)


class TimingPoller:
    """The supervisor's `status`, asked once every `every_s` from a thread of its own (never from a step)."""

    def __init__(self, run_dir: Any, every_s: float):
        self.run_dir, self.every_s = run_dir, every_s
        self.latest: dict[str, Any] | None = None
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, name="view-timing", daemon=True)
        if run_dir is not None:
            self.thread.start()

    def _loop(self) -> None:
        from pipeline.control import request

        while not self.stop.wait(self.every_s):
            try:
                reply = request(self.run_dir, {"cmd": "status"}, timeout=1.0)
            except Exception:  # no supervisor (a test, a lockstep run): no timing
                continue
            if reply.get("ok"):
                self.latest = {name: {k: s.get(k) for k in ("achieved_hz", "state", "restarts")}
                               for name, s in reply.get("stages", {}).items()}

    def take(self) -> dict[str, Any] | None:
        latest, self.latest = self.latest, None
        return latest

    def close(self) -> None:
        self.stop.set()


class Viewer(Stage):
    Params = ViewerParams
    wall_clock_only = "the live view shows the run as it happens, on the wall clock"

    @classmethod
    def ports(cls, params: BaseModel) -> tuple[dict[str, Port], dict[str, Port]]:
        return {ch: Port(any_arrays=True, kind=None) for ch in params.channels}, {}

    def setup(self, ctx: StageContext) -> None:
        p = ctx.params
        self.server = self.rerun = None
        self.context = foxglove.Context()
        if p.rrd is not None:
            from stages.record.rerun_sink import RerunFile

            sizes = [a.shape[0] for port, spec in ctx.reads.items() if p.channels[port].convert == "map"
                     for a in spec.arrays if a.name == "obstacles"]
            self.rerun = RerunFile(p.rrd, map_size=sizes[0] if sizes else None)
        else:
            self.server = foxglove.start_server(name=f"rtnav {ctx.run}", host="127.0.0.1", port=p.port,
                                                context=self.context)
            ctx.log.info("live view: ws://127.0.0.1:%d (open it in the Foxglove app)", self.server.port)
        self.typed = TypedChannels(self.context)
        schema = foxglove.Schema(name="rtnav.Timing", encoding="jsonschema", data=json.dumps(TIMING_SCHEMA).encode())
        self.timing_channel = foxglove.Channel("/rtnav/timing", schema=schema, message_encoding="json",
                                               context=self.context)
        self.timing = TimingPoller(ctx.run_dir, p.timing_every_s)
        self.new = NewMessages()
        self.shown_at: dict[str, float] = {}
        self.shown = self.skipped = 0
        self._results_at = 0.0

    def step(self, inputs: Inputs) -> Outputs | None:
        p = self.ctx.params
        now = time.monotonic()
        newest: dict[str, Any] = {}
        for port, m in self.new(inputs):  # only the newest of a ring's burst is shown
            if port in newest:
                self.skipped += 1
            newest[port] = m
        for port, m in newest.items():
            if now - self.shown_at.get(port, -1e9) < 1.0 / p.max_hz:
                self.skipped += 1
                continue
            self.shown_at[port] = now
            self.shown += 1
            channel, kind = self.ctx.channels.get(port, port), p.channels[port].convert
            if self.rerun is not None:
                self.rerun.log(kind, channel, m.arrays, m.meta, m.sim_time)
                continue
            log_time = self.typed.epoch_ns(m.write_ns)
            for topic, msg in convert(kind, channel, m.arrays, m.meta, m.sim_time):
                self.typed.log(topic, msg, log_time)
        timing = self.timing.take()
        if timing is not None:
            if self.rerun is not None:
                self.rerun.log_timing(timing)
            else:
                self.timing_channel.log(timing)
        if now - self._results_at >= 1.0:
            self._results_at = now
            self._write_results()
        return None

    def _write_results(self) -> None:
        fields = {"view_messages": self.shown, "view_skipped": self.skipped,
                  "view_dropped": sum(self.new.dropped.values())}
        if self.server is not None:
            fields["view_url"] = f"ws://127.0.0.1:{self.server.port}"
        if self.ctx.params.rrd is not None:
            fields["view_rrd"] = self.ctx.params.rrd
        self.ctx.write_results(fields, COLUMNS)

    def teardown(self) -> None:
        timing = getattr(self, "timing", None)
        if timing is None:
            return
        timing.close()
        self._write_results()
        self.typed.close()
        self.timing_channel.close()
        if self.server is not None:
            self.server.stop()
        if self.rerun is not None:
            self.rerun.close()
        self.timing = None
