"""`Ring`: one writer, many readers, each reader with its own cursor, every message in order.

Policy per channel: `overwrite` (the writer never waits; a reader that falls `depth` messages
behind loses the oldest ones and counts them as drops) or `block` (the writer waits, up to its
timeout, until every live reader has consumed the message it is about to overwrite). Readers sleep
on their own semaphore; the writer posts it only to readers that said they are waiting.
"""

from __future__ import annotations

import contextlib
import time

import numpy as np
import posix_ipc

from shm.atomic import compare_exchange, load_acquire, load_seq_cst, store_seq_cst
from shm.cell import CellAccess, Message
from shm.endpoint import Endpoint
from shm.errors import RingFullTimeout, SpecError
from shm.layout import MessageSpec
from shm.segment import OFF_WRITER_WAITING, R_CURSOR, R_DROPS, Segment

POLICIES = ("overwrite", "block")


class Ring(Endpoint):
    """Ordered channel. The creator or an attached writer writes; `attach`ed readers read in order."""

    def __init__(self, seg: Segment, reader: bool, start_after: int | None = None):
        self.seg = seg
        self.channel = seg.channel
        self.cells = CellAccess(seg)
        self.depth = seg.cells
        self.policy = seg.policy
        self._seq: int | None = None
        self._reader: int | None = None
        self._cursor = 0
        self.drops = 0  # this reader's lost messages (overwrite policy)
        if reader:
            self._reader = seg.claim_reader()
            self._cursor = seg.published() if start_after is None else min(start_after, seg.published())
            self._store_cursor()

    @classmethod
    def create(cls, run: str, channel: str, spec: MessageSpec, depth: int = 8,
               policy: str = "overwrite", max_readers: int = 8) -> Ring:
        if policy not in POLICIES:
            raise SpecError(f"channel {channel!r}: policy {policy!r}, expected overwrite or block")
        return cls(Segment.create(run, channel, "ring", spec, depth, max_readers, policy), reader=False)

    @classmethod
    def attach(cls, run: str, channel: str, spec: MessageSpec | None = None, reader: bool = True,
               wait_s: float = 0.0, start_after: int | None = None) -> Ring:
        """Attach; a reader reads what is published after the newest message so far, or after
        message `start_after` (a hot-swapped stage continues where its predecessor stopped)."""
        return cls(Segment.attach(run, channel, "ring", spec, wait_s), reader=reader, start_after=start_after)

    @property
    def spec(self) -> MessageSpec:
        return self.seg.spec

    # ---- writer ------------------------------------------------------------------------------
    def _cell_of(self, seq: int) -> int:
        return seq % self.depth

    def _make_room(self, seq: int, timeout: float) -> None:
        if self.policy == "block":
            self._wait_for_room(seq, timeout)

    def _room_for(self, seq: int) -> bool:
        oldest_needed = seq - self.depth  # the message whose cell `seq` reuses
        mm = self.seg.mm
        return all(load_seq_cst(mm, self.seg.reader_offset(i) + R_CURSOR) >= oldest_needed
                   for i in self.seg.live_readers())

    def _wait_for_room(self, seq: int, timeout: float) -> None:
        if self._room_for(seq):
            return
        deadline = time.monotonic() + timeout
        sem = self.seg.semaphore("w")
        mm = self.seg.mm
        while True:
            store_seq_cst(mm, OFF_WRITER_WAITING, 1)
            if self._room_for(seq):
                store_seq_cst(mm, OFF_WRITER_WAITING, 0)
                return
            left = deadline - time.monotonic()
            if left <= 0:
                store_seq_cst(mm, OFF_WRITER_WAITING, 0)
                raise RingFullTimeout(f"channel {self.channel!r}: ring of {self.depth} stayed full "
                                      f"for {timeout:.3f} s (a reader is not keeping up)")
            # Wake at least every 50 ms to notice readers that died holding the ring full.
            with contextlib.suppress(posix_ipc.BusyError):
                sem.acquire(min(left, 0.05))

    # ---- reader ------------------------------------------------------------------------------
    def _store_cursor(self) -> None:
        assert self._reader is not None
        off = self.seg.reader_offset(self._reader)
        store_seq_cst(self.seg.mm, off + R_CURSOR, self._cursor)
        if self.policy == "block" and load_seq_cst(self.seg.mm, OFF_WRITER_WAITING) == 1 and \
                compare_exchange(self.seg.mm, OFF_WRITER_WAITING, 1, 0):
            self.seg.semaphore("w").release()

    def _drop(self, n: int) -> None:
        assert self._reader is not None
        self.drops += n
        off = self.seg.reader_offset(self._reader) + R_DROPS
        store_seq_cst(self.seg.mm, off, load_acquire(self.seg.mm, off) + n)

    @property
    def cursor(self) -> int:
        """Sequence number of the last message this reader consumed."""
        return self._cursor

    def pending(self) -> int:
        """Messages published but not yet read by this reader (may exceed depth: those are lost)."""
        return self.seg.published() - self._cursor

    def read(self, timeout: float = 0.0, out: dict[str, np.ndarray] | None = None) -> Message | None:
        """The next message in order, waiting up to `timeout` s for one; None if none came."""
        if self._reader is None:
            raise SpecError(f"channel {self.channel!r}: attached with reader=False")
        deadline = time.monotonic() + timeout
        while True:
            nxt = self._cursor + 1
            w = self.seg.published()
            if w < nxt:
                left = deadline - time.monotonic()
                if left <= 0 or not self.seg.wait_published(self._reader, nxt, left):
                    return None
                continue
            if w - nxt >= self.depth:  # lapped: those cells already hold newer messages
                self._drop(w - self.depth + 1 - nxt)
                nxt = w - self.depth + 1
            msg = self.cells.read(nxt % self.depth, out, expect_seq=nxt)
            if msg is None:  # the writer is reusing this cell (or abandoned a write there): nxt is lost
                self._drop(1)
                self._cursor = nxt
                self._store_cursor()
                continue
            self._cursor = nxt
            self._store_cursor()
            return msg
