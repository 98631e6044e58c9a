"""SIGTERM raises KeyboardInterrupt inside the block, and the handler before it is back after."""

from __future__ import annotations

import os
import signal
import time

import pytest

from pipeline.interrupt import sigterm_as_interrupt


def test_sigterm_is_ctrl_c_inside_the_block_only() -> None:
    seen: list[int] = []
    old = signal.signal(signal.SIGTERM, lambda *a: seen.append(1))
    try:
        with pytest.raises(KeyboardInterrupt), sigterm_as_interrupt():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler runs at once; the sleep is cut short
        assert seen == []
        os.kill(os.getpid(), signal.SIGTERM)
        assert seen == [1]
    finally:
        signal.signal(signal.SIGTERM, old)
