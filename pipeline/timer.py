"""A drift-free periodic timer: ticks at t0 + k * period; a late tick is counted missed, not bunched."""

from __future__ import annotations

import math
import time


class Ticker:
    def __init__(self, rate_hz: float, start: float | None = None):
        self.period = 1.0 / rate_hz
        self.t0 = time.monotonic() if start is None else start
        self.k = 0
        self.missed = 0

    def next_deadline(self) -> float:
        return self.t0 + self.k * self.period

    def wait(self, max_wait: float) -> bool:
        """Sleep until the next tick (at most `max_wait` s). True when the tick is due.

        If the caller is past one or more whole periods beyond the tick, those ticks are counted as
        missed and skipped, so the schedule never bunches up to catch up.
        """
        now = time.monotonic()
        due = self.next_deadline()
        if now < due:
            time.sleep(min(due - now, max_wait))
            if time.monotonic() < due:
                return False
            now = time.monotonic()
        late = now - due
        if late >= self.period:
            skipped = math.floor(late / self.period)
            self.missed += skipped
            self.k += skipped
        self.k += 1
        return True
