"""The recorder: a stage that reads channels like any other reader and writes them to an MCAP file.

`python -m pipeline run GRAPH --record obs,detections` adds it to the graph
(`stages.record.transform.add_recorder`). Each channel goes to the file twice: raw
(`stages.record.raw`: the message exactly, for replay) and, where its kind has a conversion, as
Foxglove messages (`stages.record.convert`). It runs in its own process on its own timer, so a writer
never waits for it: a slot's writer never waits for anyone, and a `block` ring (whose writer would
wait for a slow reader) is refused at `--record`. When it falls behind it misses messages: a slot
message overwritten before its step read it, a ring message lapped; each is a gap in the channel's
sequence numbers, counted in the results (`record_dropped_<channel>`), never waited for.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from pydantic import BaseModel, Field

from pipeline.ports import Port
from pipeline.stage import Column, Inputs, Outputs, Stage, StageContext, StageParams
from stages.record import raw
from stages.record.convert import convert
from stages.record.sink import NewMessages, TypedChannels

RESULTS_EVERY_S = 1.0
COLUMNS = [Column("record_messages", "recorded", "d"), Column("record_dropped", "missed", "d"),
           Column("record_mb", "MB", ".1f")]


class RecordedChannel(BaseModel):
    kind: Literal["slot", "ring"]
    convert: str = "raw"  # the conversion (stages.record.convert.KINDS), or raw only


class RecorderParams(StageParams):
    path: str = "run.mcap"  # relative to the run folder
    channels: dict[str, RecordedChannel] = Field(min_length=1)  # a read port per channel, named like it
    foxglove: bool = True  # also the Foxglove-typed topics (False: raw only, for replay)
    compression: Literal["lz4", "zstd", "none"] = "lz4"


class Recorder(Stage):
    Params = RecorderParams
    lockstep_latency_ms = 0.0  # an observer: under lockstep what it records does not depend on this machine

    @classmethod
    def ports(cls, params: BaseModel) -> tuple[dict[str, Port], dict[str, Port]]:
        return {ch: Port(any_arrays=True, kind=None) for ch in params.channels}, {}

    def setup(self, ctx: StageContext) -> None:
        p = ctx.params
        self.path = Path(p.path) if ctx.run_dir is None else ctx.run_dir / p.path
        self.context = foxglove.Context()
        compression = {"lz4": MCAPCompression.Lz4, "zstd": MCAPCompression.Zstd, "none": None}[p.compression]
        # one thread: the recorder's compression must not take the cores the pipeline runs on
        options = MCAPWriteOptions(compression=compression, compression_threads=0, profile="")
        self.writer = foxglove.open_mcap(self.path, context=self.context, writer_options=options)
        self.typed = TypedChannels(self.context)
        self.raw = {}
        for port, spec in ctx.reads.items():
            name = ctx.channels.get(port, port)
            schema = foxglove.Schema(name=raw.SCHEMA_NAME, encoding=raw.SCHEMA_ENCODING,
                                     data=raw.layout_bytes(name, p.channels[port].kind, spec))
            self.raw[port] = (foxglove.Channel(raw.topic_of(name), schema=schema, message_encoding=raw.MESSAGE_ENCODING,
                                               context=self.context, metadata={"rtnav.channel": name}), spec.arrays)
        self.writer.write_metadata("rtnav", {"run": ctx.run, "stage": ctx.name,
                                             "epoch_offset_ns": str(self.typed.offset_ns)})
        self.new = NewMessages()
        self.messages = 0
        self._results_at = 0.0

    def step(self, inputs: Inputs) -> Outputs | None:
        p = self.ctx.params
        for port, m in self.new(inputs):
            log_time = self.typed.epoch_ns(m.write_ns)
            channel, layout = self.raw[port]
            channel.log(raw.encode(m.seq, m.write_ns, m.sim_time, m.frame_id, m.meta, m.arrays, layout),
                        log_time=log_time)
            if p.foxglove:
                for topic, msg in convert(p.channels[port].convert, self.ctx.channels.get(port, port), m.arrays,
                                          m.meta, m.sim_time):
                    self.typed.log(topic, msg, log_time)
            self.messages += 1
        now = self.ctx.now_ns() / 1e9  # the run's clock: virtual under lockstep
        if now - self._results_at >= RESULTS_EVERY_S:
            self._results_at = now
            self._write_results()
        return None

    def _write_results(self) -> None:
        size = self.path.stat().st_size if self.path.exists() else 0
        fields = {"record_file": str(self.path), "record_messages": self.messages,
                  "record_dropped": sum(self.new.dropped.values()), "record_mb": size / 1e6}
        for port in self.raw:
            name = self.ctx.channels.get(port, port)
            fields[f"record_messages_{name}"] = self.new.seen[port]
            fields[f"record_dropped_{name}"] = self.new.dropped[port]
        self.ctx.write_results(fields, COLUMNS)

    def teardown(self) -> None:
        writer = getattr(self, "writer", None)
        if writer is None:
            return
        self.typed.close()
        for channel, _ in self.raw.values():
            channel.close()
        writer.close()
        self.writer = None
        self._write_results()
