"""Span recording in a stage (cheap: a row in a preallocated array) and its flush to the trace ring.

The trace ring uses the `overwrite` policy: a stage never waits for the supervisor to drain it; a
batch lost that way shows up as the supervisor's drops on that ring.
"""

from __future__ import annotations

import time

import numpy as np

from pipeline.internal import SPAN_FIELDS, SPANS_PER_BATCH
from shm import Ring

FLUSH_EVERY_S = 0.2


class SpanRecorder:
    """Collects spans and ships them in batches of up to SPANS_PER_BATCH, at least every 0.2 s."""

    def __init__(self, ring: Ring | None, gen: int):
        self.ring = ring
        self.gen = gen
        self.buf = np.zeros((SPANS_PER_BATCH, len(SPAN_FIELDS)), np.int64)
        self.n = 0
        self.last_flush = time.monotonic()
        self.kept: list[np.ndarray] = []  # without a ring (single-process runner) spans stay here

    def record(self, start_ns: int, end_ns: int, in_seq: int, in_stamp_ns: int, out_seq: int, flags: int,
               missed_before: int) -> None:
        row = self.buf[self.n]
        row[0], row[1], row[2], row[3] = start_ns, end_ns, in_seq, in_stamp_ns
        row[4], row[5], row[6], row[7] = out_seq, flags, missed_before, self.gen
        self.n += 1
        if self.n == SPANS_PER_BATCH:
            self.flush()

    def maybe_flush(self) -> None:
        if self.n and time.monotonic() - self.last_flush >= FLUSH_EVERY_S:
            self.flush()

    def flush(self) -> None:
        self.last_flush = time.monotonic()
        if self.n == 0:
            return
        if self.ring is None:
            self.kept.append(self.buf[: self.n].copy())
        else:
            self.ring.write({"spans": self.buf}, {"n": self.n})
        self.n = 0

    def spans(self) -> np.ndarray:
        """Spans kept locally (single-process runner)."""
        self.flush()
        if not self.kept:
            return np.zeros((0, len(SPAN_FIELDS)), np.int64)
        return np.concatenate(self.kept)
