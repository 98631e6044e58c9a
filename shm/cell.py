"""Seqlock write and read of one message cell, shared by `Slot` and `Ring`.

Writer: lock := odd (release fence), fill header, metadata and arrays, lock := even (release).
Reader: v1 := lock (acquire), odd means busy; copy or view; acquire fence; v2 := lock; v1 != v2
means the writer came back to this cell meanwhile and the copy may be torn, so it is discarded.
The fences are real acquire/release operations (shm/_atomic.c), so this holds on ARM as on x86.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shm.atomic import (
    commit_publish,
    fence_acquire,
    fence_release,
    load_acquire,
    snapshot_header,
    store_release,
)
from shm.layout import CELL_HEADER_BYTES, LOCK_OFFSET, unpack_meta
from shm.segment import OFF_PUBLISHED, OFF_WAITERS, Segment

# Header after the lock word: seq, write_ns, sim_time, frame_id, meta_len, payload_bytes, spare.
FIELDS = struct.Struct("<QQdqQQQ")
FIELDS_OFFSET = 8
assert FIELDS_OFFSET + FIELDS.size == CELL_HEADER_BYTES


@dataclass
class Message:
    """One complete message as a reader sees it."""

    seq: int
    write_ns: int
    sim_time: float
    frame_id: int
    meta: Any
    arrays: dict[str, np.ndarray] = field(default_factory=dict)

    def age_ms(self, now_ns: int | None = None) -> float:
        """Milliseconds since the writer stamped it (CLOCK_MONOTONIC is shared by all processes)."""
        return ((now_ns if now_ns is not None else time.monotonic_ns()) - self.write_ns) / 1e6


class CellAccess:
    """Cached views and offsets of every cell of one segment."""

    def __init__(self, seg: Segment):
        self.seg = seg
        self.mm = seg.mm
        self.layout = seg.layout
        self.bases = [seg.cell_base(i) for i in range(seg.cells)]
        self._ro: list[dict[str, np.ndarray]] | None = None
        self._rw: list[dict[str, np.ndarray]] | None = None

    def ro_views(self, cell: int) -> dict[str, np.ndarray]:
        if self._ro is None:
            self._ro = [self.layout.views(self.mm, b, writable=False) for b in self.bases]
        return self._ro[cell]

    def rw_views(self, cell: int) -> dict[str, np.ndarray]:
        if self._rw is None:
            self._rw = [self.layout.views(self.mm, b, writable=True) for b in self.bases]
        return self._rw[cell]

    def drop_views(self) -> None:
        self._ro = self._rw = None

    # ---- writer ----------------------------------------------------------------------------------
    def begin(self, cell: int) -> int:
        """Mark `cell` busy; returns the odd lock value to pass to `commit`."""
        base = self.bases[cell]
        v = load_acquire(self.mm, base + LOCK_OFFSET) | 1  # a writer killed mid-write left it odd
        store_release(self.mm, base + LOCK_OFFSET, v)
        fence_release()  # the odd lock is visible before any payload byte
        return v

    def commit(self, cell: int, lock: int, seq: int, write_ns: int, sim_time: float, frame_id: int,
               meta_blob: bytes) -> None:
        """Finish the write begun by `begin`, publish `seq` and wake the readers that wait for it."""
        base = self.bases[cell]
        if meta_blob:
            m = base + self.layout.meta_offset
            self.mm[m : m + len(meta_blob)] = meta_blob
        waiters = commit_publish(self.mm, base, lock, seq, write_ns, float(sim_time), int(frame_id),
                                 len(meta_blob), self.layout.payload_bytes, OFF_PUBLISHED, OFF_WAITERS)
        if waiters:
            self.seg.wake(waiters)

    def abandon(self, cell: int, lock: int) -> None:
        """End a write that failed: the cell is marked empty (seq 0) and nothing is published."""
        base = self.bases[cell]
        FIELDS.pack_into(self.mm, base + FIELDS_OFFSET, 0, 0, 0.0, 0, 0, 0, 0)
        store_release(self.mm, base + LOCK_OFFSET, lock + 1)

    # ---- reader ------------------------------------------------------------------------------
    def snapshot(self, cell: int) -> tuple[int, int, int, float, int, bytes] | None:
        """(lock, seq, write_ns, sim_time, frame_id, meta bytes) copied whole, or None if busy/torn."""
        return snapshot_header(self.mm, self.bases[cell], self.layout.meta_offset, self.layout.spec.meta_max)

    def still(self, cell: int, lock: int) -> bool:
        """True if `cell` was not touched since `lock` was read (everything read before is whole)."""
        fence_acquire()
        return load_acquire(self.mm, self.bases[cell] + LOCK_OFFSET) == lock

    def read(self, cell: int, out: dict[str, np.ndarray] | None = None, expect_seq: int = 0) -> Message | None:
        """Copy out a whole message, or None if the cell is busy, was rewritten while copying, or (with
        `expect_seq`) holds another message than that one."""
        snap = self.snapshot(cell)
        if snap is None:
            return None
        lock, seq, write_ns, sim_time, frame_id, meta = snap
        if seq == 0 or (expect_seq and seq != expect_seq):
            return None
        arrays = {}
        for name, view in self.ro_views(cell).items():
            if out is not None and name in out:
                np.copyto(out[name], view, casting="no")
                arrays[name] = out[name]
            else:
                arrays[name] = view.copy()
        if not self.still(cell, lock):
            return None
        return Message(seq, write_ns, sim_time, frame_id, unpack_meta(meta), arrays)
