"""`Slot`: latest-value channel, one writer, many readers, seqlock over N cells.

The writer fills the cell after the last published one and then publishes its sequence number, so a
reader copying the newest message has N-1 writes of slack before the writer comes back to that
cell. A writer never waits for a reader; a reader that loses the race simply retries on the newer
message. One cell is refused: a prototype with one cell gave its reader 2 frames/s at full speed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shm.cell import CellAccess, Message
from shm.endpoint import Endpoint
from shm.errors import TransportError
from shm.layout import MessageSpec, unpack_meta
from shm.segment import Segment

MAX_RETRIES = 10_000


@dataclass(slots=True)
class Borrowed:
    """Read-only views into a cell. `valid` is set when the `borrow()` block exits."""

    seq: int
    write_ns: int
    sim_time: float
    frame_id: int
    meta: Any
    arrays: dict[str, np.ndarray]
    _cells: CellAccess = field(repr=False)
    _cell: int = field(repr=False)
    _lock: int = field(repr=False)
    valid: bool | None = None

    def still_valid(self) -> bool:
        """True if the writer has not come back to this cell since the borrow began."""
        return self._cells.still(self._cell, self._lock)

    def age_ms(self, now_ns: int | None = None) -> float:
        return ((now_ns if now_ns is not None else time.monotonic_ns()) - self.write_ns) / 1e6


class _BorrowBlock:
    """The `with` block of `Slot.borrow` (a plain class: cheaper than a generator on the hot path)."""

    __slots__ = ("borrowed", "newer_than", "slot")

    def __init__(self, slot: Slot, newer_than: int):
        self.slot = slot
        self.newer_than = newer_than
        self.borrowed: Borrowed | None = None

    def __enter__(self) -> Borrowed | None:
        self.borrowed = self.slot._borrow(self.newer_than)
        return self.borrowed

    def __exit__(self, *exc: object) -> None:
        if self.borrowed is not None:
            self.borrowed.valid = self.borrowed.still_valid()


class Slot(Endpoint):
    """Latest-value channel. `create` it once; `attach` from the writer and from every reader."""

    def __init__(self, seg: Segment):
        self.seg = seg
        self.channel = seg.channel
        self.cells = CellAccess(seg)
        self.n = seg.cells
        self._seq: int | None = None  # writer's last sequence number, once it holds the role
        self._reader: int | None = None
        self.retries = 0  # reads discarded because the writer came back to the cell meanwhile

    @classmethod
    def create(cls, run: str, channel: str, spec: MessageSpec, cells: int = 3,
               max_readers: int = 8) -> Slot:
        return cls(Segment.create(run, channel, "slot", spec, cells, max_readers))

    @classmethod
    def attach(cls, run: str, channel: str, spec: MessageSpec | None = None, wait_s: float = 0.0) -> Slot:
        return cls(Segment.attach(run, channel, "slot", spec, wait_s))

    @property
    def spec(self) -> MessageSpec:
        return self.seg.spec

    def _cell_of(self, seq: int) -> int:
        return seq % self.n

    # ---- reader ------------------------------------------------------------------------------
    def latest_seq(self) -> int:
        """Sequence number of the newest published message (0: none yet)."""
        return self.seg.published()

    def read(self, newer_than: int = 0, out: dict[str, np.ndarray] | None = None) -> Message | None:
        """Copy out the newest complete message, or None if none is newer than `newer_than`."""
        for _ in range(MAX_RETRIES):
            p = self.seg.published()
            if p == 0 or p <= newer_than:
                return None
            msg = self.cells.read(p % self.n, out)
            if msg is not None:
                return msg
            self.retries += 1
        raise TransportError(f"channel {self.channel!r}: no whole message after {MAX_RETRIES} tries")

    def read_latest(self, max_age_ms: float, newer_than: int = 0) -> Message | None:
        """Like `read`, but refuses (None) a message stamped more than `max_age_ms` ago."""
        msg = self.read(newer_than)
        if msg is None or msg.age_ms() > max_age_ms:
            return None
        return msg

    def borrow(self, newer_than: int = 0) -> _BorrowBlock:
        """`with slot.borrow() as b:` read-only views of the newest message, no copy (None if none
        is newer than `newer_than`); after the block, `b.valid` says whether it stayed whole."""
        return _BorrowBlock(self, newer_than)

    def _borrow(self, newer_than: int) -> Borrowed | None:
        for _ in range(MAX_RETRIES):
            p = self.seg.published()
            if p == 0 or p <= newer_than:
                return None
            cell = p % self.n
            snap = self.cells.snapshot(cell)
            if snap is None:
                self.retries += 1
                continue
            lock, seq, write_ns, sim_time, frame_id, meta = snap
            return Borrowed(seq, write_ns, sim_time, frame_id, unpack_meta(meta), self.cells.ro_views(cell),
                            self.cells, cell, lock)
        raise TransportError(f"channel {self.channel!r}: no whole message after {MAX_RETRIES} tries")

    def wait(self, newer_than: int, timeout: float) -> bool:
        """Sleep (on a semaphore) until a message newer than `newer_than` is published."""
        if self._reader is None:
            self._reader = self.seg.claim_reader()
        return self.seg.wait_published(self._reader, newer_than + 1, timeout)
