"""Writing by loan, shared by `Slot` and `Ring`: fill a cell in place, then commit or abandon it.

`write()` is a loan too: check everything, take the cell, copy the arrays in, commit. A caller that
can produce its data in place (a renderer, a stage forwarding borrowed inputs) skips that copy.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from shm.cell import CellAccess
from shm.segment import Segment


@dataclass
class Loan:
    """Writable views into the cell being written; set the header fields before committing."""

    arrays: dict[str, np.ndarray]
    meta: Any = None
    sim_time: float = 0.0
    frame_id: int = 0
    stamp_ns: int | None = None  # None: stamped when committed, i.e. when the data is ready
    seq: int = 0
    cell: int = 0
    lock: int = 0


class LoanWriter:
    """The writer side of a channel. Subclasses say which cell a sequence number goes to."""

    seg: Segment
    cells: CellAccess
    channel: str
    _seq: int | None

    def _cell_of(self, seq: int) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    def _make_room(self, seq: int, timeout: float) -> None:
        """Wait until `seq` may be written (a `block` ring); the default never waits."""

    def claim_writer(self) -> None:
        """Take the writer role now (WriterConflict while another live process holds it); the
        sequence continues from the last published message."""
        self.seg.claim_writer()
        self._seq = self.seg.published()

    def release_writer(self) -> None:
        """Give up the writer role (a hot swap hands it to another process)."""
        self.seg.release_writer()
        self._seq = None

    def writer_alive(self) -> bool:
        return self.seg.writer_alive()

    def begin_loan(self, timeout: float = 1.0) -> Loan:
        """Take the next cell for writing; nothing is visible to readers until `commit_loan`."""
        if self._seq is None:
            self.claim_writer()
        seq = self._seq + 1  # type: ignore[operator]
        self._make_room(seq, timeout)
        cell = self._cell_of(seq)
        lock = self.cells.begin(cell)
        return Loan(self.cells.rw_views(cell), seq=seq, cell=cell, lock=lock)

    def commit_loan(self, loan: Loan) -> int:
        """Publish a filled loan; returns its sequence number. On a metadata error, nothing is published
        and the loan is abandoned."""
        try:
            blob = self.cells.layout.pack_meta(loan.meta, self.channel)
        except BaseException:
            self.abandon_loan(loan)
            raise
        return self._commit(loan, blob)

    def _commit(self, loan: Loan, meta_blob: bytes) -> int:
        stamp = time.monotonic_ns() if loan.stamp_ns is None else loan.stamp_ns
        self.cells.commit(loan.cell, loan.lock, loan.seq, stamp, loan.sim_time, loan.frame_id, meta_blob)
        self._seq = loan.seq
        return loan.seq

    def abandon_loan(self, loan: Loan) -> None:
        """End a loan without publishing it."""
        self.cells.abandon(loan.cell, loan.lock)

    @contextmanager
    def loan(self, timeout: float = 1.0) -> Iterator[Loan]:
        """`with ch.loan() as ln:` fill `ln.arrays` in place (every element: the cell holds whatever it
        last carried); published when the block exits without error."""
        ln = self.begin_loan(timeout)
        try:
            yield ln
        except BaseException:
            self.abandon_loan(ln)
            raise
        self.commit_loan(ln)

    def write(self, arrays: Mapping[str, np.ndarray], meta: Any = None, *, sim_time: float = 0.0,
              frame_id: int = 0, stamp_ns: int | None = None, timeout: float = 1.0) -> int:
        """Copy one message in and publish it; returns its sequence number. Errors (wrong dtype or
        shape, metadata over its size) are raised before any byte is written. Only a `block` ring
        waits, up to `timeout` s (then RingFullTimeout)."""
        stamp = time.monotonic_ns() if stamp_ns is None else stamp_ns
        checked = self.cells.layout.check_arrays(arrays, self.channel)
        blob = self.cells.layout.pack_meta(meta, self.channel)
        ln = self.begin_loan(timeout)
        for name, src in checked.items():
            np.copyto(ln.arrays[name], src, casting="no")
        ln.sim_time, ln.frame_id, ln.stamp_ns = sim_time, frame_id, stamp
        return self._commit(ln, blob)
