"""The graph changes behind `run --record`, `run --view` and `replay`: stages added or swapped in.

Each takes a graph as `pipeline.checks.resolve_graph` returns it (every channel's layout known) and
returns the new graph, checked again. A mistake is one line naming the flag and the channel.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.checks import load_stage, resolve_graph
from pipeline.errors import UserError
from pipeline.graph import ArrayDecl, Graph, StageDecl
from stages.record.convert import RAW, kind_of
from stages.record.recording import Recording

RECORDER = "stages.record.recorder:Recorder"
REPLAY = "stages.record.replay:Replay"
RECORD_HZ = 100  # the recorder's timer: a slot written faster than this loses messages (counted)
REPLAY_HZ = 200  # the replay's timer: the granularity of its timing, and `fast`'s pace


def channel_names(flag: str, value: str, graph: Graph, file: str) -> list[str]:
    """The channels of a comma-separated list, each one the graph has."""
    names = [n.strip() for n in value.split(",") if n.strip()]
    if not names:
        raise UserError(f"{flag} {value!r}: expected channel names separated by commas")
    for n in names:
        if n not in graph.channels:
            raise UserError(f"{flag}: no channel {n!r} in {file} (its channels: {', '.join(graph.channels)})")
    return list(dict.fromkeys(names))


def _free_name(graph: Graph, name: str, flag: str) -> str:
    if name in graph.stages:
        raise UserError(f"{flag}: the graph already has a stage named {name!r}")
    return name


def writer_kind(graph: Graph, channel: str, file: str) -> str:
    """The conversion of a channel (`stages.record.convert.kind_of`), from its writer's port."""
    writer = graph.writer_of(channel)
    if writer is None:
        return RAW
    cls, params = load_stage(graph, writer, file)
    port = next(p for p, ch in graph.stages[writer].writes.items() if ch == channel)
    decl = cls.ports(params)[1].get(port)
    return kind_of(decl.meta if decl is not None else None)


def readable(graph: Graph, flag: str, channels: list[str]) -> None:
    """Refuse what one more reader would disturb: a full reader table, or a `block` ring (whose writer
    waits for its slowest reader)."""
    for ch in channels:
        decl = graph.channels[ch]
        if graph.writer_of(ch) is None:
            raise UserError(f"{flag}: channel {ch!r} has no writer in this graph")
        if decl.kind == "ring" and decl.policy == "block":
            raise UserError(f"{flag}: channel {ch!r} is a ring with policy block: its writer would wait for a "
                            "reader that falls behind (not read, so the pipeline never waits on it)")
        readers = sum(ch in d.reads.values() for d in graph.stages.values())
        if readers >= decl.max_readers:
            raise UserError(f"{flag}: channel {ch!r} has {readers} readers of its max_readers {decl.max_readers}")


def add_recorder(graph: Graph, value: str, file: str, path: str = "run.mcap") -> Graph:
    """`--record CH1,CH2`: a recorder stage reading those channels into RUN/`path`."""
    channels = channel_names("--record", value, graph, file)
    readable(graph, "--record", channels)
    params = {"path": path, "channels": {ch: {"kind": graph.channels[ch].kind, "convert": writer_kind(graph, ch, file)}
                                         for ch in channels}}
    stage = StageDecl(impl=RECORDER, rate_hz=RECORD_HZ, budget_ms=50, reads={ch: ch for ch in channels},
                      params=params)
    name = _free_name(graph, "recorder", "--record")
    return resolve_graph(graph.model_copy(update={"stages": {**graph.stages, name: stage}}), file)[0]


def without_stages(graph: Graph, value: str | None, file: str) -> Graph:
    """`--without S1,S2`: the graph without those stages (and without the channels only they wrote)."""
    if not value:
        return graph
    names = [n.strip() for n in value.split(",") if n.strip()]
    for n in names:
        if n not in graph.stages:
            raise UserError(f"--without: no stage {n!r} in {file} (its stages: {', '.join(graph.stages)})")
    stages = {n: d for n, d in graph.stages.items() if n not in names}
    return graph.model_copy(update={"stages": stages})


def with_replay(graph: Graph, recording: str, file: str, speed: Any = "recorded",
                only: str | None = None) -> Graph:
    """`replay RUN/run.mcap GRAPH`: the writers of the recorded channels (or of `only`) replaced by a
    replay stage publishing the recording. A replaced writer's other channels go with it; one that a
    remaining stage reads is an error (record it too, or leave that reader out: `--without`)."""
    rec = Recording(recording)
    try:
        layouts = dict(rec.layouts)
    finally:
        rec.close()
    if only is not None:
        replayed = channel_names("--channels", only, graph, file)
        missing = [c for c in replayed if c not in layouts]
        if missing:
            raise UserError(f"--channels: {recording} holds no channel {missing[0]!r} (it holds: "
                            f"{', '.join(layouts)})")
    else:
        replayed = [c for c in layouts if c in graph.channels]
        if not replayed:
            raise UserError(f"{recording}: none of its channels ({', '.join(layouts)}) is a channel of {file}")
    writers = {w for c in replayed if (w := graph.writer_of(c)) is not None}
    stages = {n: d for n, d in graph.stages.items() if n not in writers}
    dropped = [c for w in writers for c in graph.stages[w].writes.values() if c not in replayed]
    for ch in dropped:
        reader = next((n for n, d in stages.items() if ch in d.reads.values()), None)
        if reader is not None:
            writer = graph.writer_of(ch)
            raise UserError(f"replay: stage {writer!r} writes {ch!r}, which {recording} does not replay, and stage "
                            f"{reader!r} reads it (record {ch!r} too, or leave {reader!r} out: --without {reader})")
    channels = {n: c for n, c in graph.channels.items() if n not in dropped}
    for ch in replayed:  # the channel as recorded: the consumers' port checks compare against it
        lay, decl = layouts[ch], channels[ch]
        arrays = {a: ArrayDecl(**d) for a, d in lay.arrays_decl().items()}
        channels[ch] = decl.model_copy(update={"arrays": arrays, "meta_max": max(lay.meta_max, decl.meta_max or 0)})
    params = {"path": str(Path(recording).resolve()), "speed": speed,
              "channels": {ch: {"kind": channels[ch].kind} for ch in replayed}}
    stages[_free_name(graph.model_copy(update={"stages": stages}), "replay", "replay")] = StageDecl(
        impl=REPLAY, rate_hz=REPLAY_HZ, budget_ms=20, writes={ch: ch for ch in replayed}, params=params)
    return resolve_graph(graph.model_copy(update={"stages": stages, "channels": channels}), file)[0]
