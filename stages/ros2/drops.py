"""Counting what the bridge refused: one log line for each of the first few of a kind, then a count."""

from __future__ import annotations

import logging
from collections import Counter

from stages.ros2.convert import Bad


class Drops:
    def __init__(self, log: logging.Logger, log_first: int = 3):
        self.log, self.log_first = log, log_first
        self.counts: Counter[str] = Counter()

    def note(self, topic: str, bad: Bad) -> None:
        """Count a refused input and log it if it is one of the first `log_first` of its kind."""
        self.counts[bad.kind] += 1
        n = self.counts[bad.kind]
        if n <= self.log_first:
            more = f" (further '{bad.kind}' drops are counted, not logged)" if n == self.log_first else ""
            self.log.warning("%s: dropped: %s%s", topic, bad.detail, more)

    @property
    def total(self) -> int:
        return sum(self.counts.values())
