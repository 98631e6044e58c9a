"""What the recorder and the live view share: the new messages of each read channel (with the ones
missed counted) and Foxglove channels made on first use, one per topic, typed by their message."""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterator
from typing import Any

import foxglove
import foxglove.channels

from pipeline.stage import Inputs, Received


class NewMessages:
    """Per read port, the messages not seen before, in order. A message is missed when the reader fell
    behind: a slot's writer overwrote it before a step read it, or a ring's writer lapped the reader.
    Both show as a gap in the channel's sequence numbers, which `dropped` counts (per port)."""

    def __init__(self) -> None:
        self.last: dict[str, int] = {}
        self.dropped: Counter[str] = Counter()
        self.seen: Counter[str] = Counter()

    def __call__(self, inputs: Inputs) -> Iterator[tuple[str, Received]]:
        for port, value in inputs.items():
            msgs = value if isinstance(value, list) else [] if value is None else [value]
            for m in msgs:
                last = self.last.get(port, 0)
                if m.seq <= last:
                    continue  # a slot's message already taken
                self.dropped[port] += m.seq - last - 1
                self.last[port] = m.seq
                self.seen[port] += 1
                yield port, m


class TypedChannels:
    """Foxglove channels on one context, made when a topic is first logged (a `RawImage` on a
    `RawImageChannel`, ...). `log_time` is the wall clock's ns: the monotonic stamps a pipeline
    message carries plus one offset taken at the start (`epoch_ns`)."""

    def __init__(self, context: foxglove.Context):
        self.context = context
        self.channels: dict[str, Any] = {}
        self.offset_ns = time.time_ns() - time.monotonic_ns()

    def epoch_ns(self, monotonic_ns: int) -> int:
        return monotonic_ns + self.offset_ns

    def log(self, topic: str, message: Any, log_time: int) -> None:
        ch = self.channels.get(topic)
        if ch is None:
            cls = getattr(foxglove.channels, f"{type(message).__name__}Channel")
            ch = self.channels[topic] = cls(topic, context=self.context)
        ch.log(message, log_time=log_time)

    def close(self) -> None:
        for ch in self.channels.values():
            ch.close()
        self.channels.clear()
