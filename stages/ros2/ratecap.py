"""At most `hz` events a second on average, whatever grid the caller polls on.

A gap rule ("at least 1/hz since the last one") polled on a timer loses rate: a 30 Hz source read
by a 100 Hz step passes on the first tick 33.3 ms after the last event, which is 40 ms, so 25 Hz
at most. A schedule keeps the rate: each event moves the next allowed time on by one period from
where it was due (not from when it happened), with at most one period of credit after a pause.
`overdue` says when a slot has passed by some slack with no event: a fixed-rate loop fills it.
"""

from __future__ import annotations

import math


class RateCap:
    def __init__(self, hz: float) -> None:
        self.period = 1.0 / hz
        self.next_at = -math.inf

    def ready(self, now: float) -> bool:
        return now >= self.next_at

    def overdue(self, now: float, slack: float) -> bool:
        """The next slot is `slack` or more behind `now` (never before the first event)."""
        return math.isfinite(self.next_at) and now >= self.next_at + slack

    def take(self, now: float) -> None:
        """An event went out at `now`."""
        self.next_at = max(self.next_at, now - self.period) + self.period
