"""Creating a graph's channels (supervisor side) and attaching a stage to them (stage side)."""

from __future__ import annotations

import contextlib
import os
import time

from pipeline.errors import UserError
from pipeline.graph import ChannelDecl, Graph
from shm import Ring, Slot, TransportError, WriterConflict
from shm.layout import CellLayout
from shm.segment import OFF_CELLS
from shm.sweep import SHM_DIR

Channel = Slot | Ring


def create_channel(run: str, name: str, decl: ChannelDecl) -> Channel:
    spec = decl.message_spec()
    if decl.kind == "slot":
        return Slot.create(run, name, spec, cells=decl.cells, max_readers=decl.max_readers)
    return Ring.create(run, name, spec, depth=decl.depth, policy=decl.policy, max_readers=decl.max_readers)


def segment_bytes(decl: ChannelDecl) -> int:
    cells = decl.cells if decl.kind == "slot" else decl.depth
    return OFF_CELLS + cells * CellLayout.of(decl.message_spec()).size


def create_graph_channels(run: str, graph: Graph) -> dict[str, Channel]:
    """Create every channel of the graph; on failure, unlink the ones already made.

    Refuses up front a graph whose channels do not fit in /dev/shm: tmpfs is sparse, so an
    oversized segment would otherwise fail later as a SIGBUS in whichever stage touched it first.
    """
    need = sum(segment_bytes(d) for d in graph.channels.values())
    try:
        st = os.statvfs(SHM_DIR)
        free = st.f_bavail * st.f_frsize
    except OSError:
        free = None
    if free is not None and need > free:
        raise UserError(f"the graph's channels need {need / 2**20:.0f} MiB of shared memory, {SHM_DIR} has "
                        f"{free / 2**20:.0f} MiB free")
    made: dict[str, Channel] = {}
    try:
        for name, decl in graph.channels.items():
            try:
                made[name] = create_channel(run, name, decl)
            except TransportError as exc:
                raise UserError(f"channels.{name}: {exc}") from None
    except BaseException:
        close_and_unlink(made.values())
        raise
    return made


def close_and_unlink(channels: object) -> None:
    for ch in list(channels):  # type: ignore[call-overload]
        with contextlib.suppress(Exception):
            ch.unlink()
        with contextlib.suppress(Exception):
            ch.close()


def attach_readers(run: str, graph: Graph, stage: str,
                   ring_cursors: dict[str, int] | None = None) -> dict[str, Channel]:
    """Readers for the stage's read ports (keyed by port); a ring reader starts after
    `ring_cursors[channel]` when given."""
    readers: dict[str, Channel] = {}
    try:
        for port, ch in graph.stages[stage].reads.items():
            cd = graph.channels[ch]
            spec = cd.message_spec()
            readers[port] = (Slot.attach(run, ch, spec) if cd.kind == "slot"
                             else Ring.attach(run, ch, spec, start_after=(ring_cursors or {}).get(ch)))
    except BaseException:
        for r in readers.values():
            r.close()
        raise
    return readers


def attach_writers(run: str, graph: Graph, stage: str) -> dict[str, Channel]:
    """Writer handles for the stage's write ports; the role itself is claimed by `claim_writers`."""
    writers: dict[str, Channel] = {}
    for port, ch in graph.stages[stage].writes.items():
        cd = graph.channels[ch]
        spec = cd.message_spec()
        writers[port] = Slot.attach(run, ch, spec) if cd.kind == "slot" else Ring.attach(run, ch, spec, reader=False)
    return writers


def claim_writers(writers: dict[str, Channel], timeout: float) -> None:
    """Take the writer role of every output, waiting for a previous holder (hot swap) to let go."""
    deadline = time.monotonic() + timeout
    for w in writers.values():
        while True:
            try:
                w.claim_writer()
                break
            except WriterConflict:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.002)


def release_writers(writers: dict[str, Channel]) -> None:
    for w in writers.values():
        w.release_writer()
