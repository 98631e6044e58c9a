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


class VirtualTicker:
    """The Ticker's schedule on the lockstep clock (integer ns): tick k falls at origin + k * 10^9 // rate.

    A stage still busy past one or more whole periods beyond its tick has those ticks counted missed
    and skipped, the same arithmetic as the wall-clock Ticker.
    """

    def __init__(self, rate_hz: float, origin_ns: int):
        self.rate_hz = rate_hz
        self.origin_ns = origin_ns
        self.k = 0
        self.missed = 0

    def tick_ns(self, k: int) -> int:
        if float(self.rate_hz).is_integer():
            return self.origin_ns + k * 10**9 // int(self.rate_hz)
        return self.origin_ns + int(k * 1e9 / self.rate_hz)

    def due_ns(self) -> int:
        return self.tick_ns(self.k)

    def take(self, now_ns: int) -> None:
        """A step starts at `now_ns` (at or after the due tick): skip the ticks it is whole periods late for."""
        late = now_ns - self.due_ns()
        period = 1e9 / self.rate_hz
        if late >= period:
            skipped = math.floor(late / period)
            self.missed += skipped
            self.k += skipped
        self.k += 1
