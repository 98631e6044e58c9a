"""SIGTERM as Ctrl-C. A job started in the background by a script inherits SIGINT ignored (POSIX),
so `kill PID` (SIGTERM) is how such a job is stopped; a command that stops cleanly on Ctrl-C should
stop the same way on it: what was measured written, nothing left behind."""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt; the previous handler is restored after."""
    old = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
