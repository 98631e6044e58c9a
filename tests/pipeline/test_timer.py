"""The drift-free timer: no drift over many ticks, late ticks counted as missed and not bunched."""

from __future__ import annotations

import time

from pipeline.timer import Ticker


def test_ticks_do_not_drift() -> None:
    t = Ticker(100.0)
    n = 0
    while n < 50:
        if t.wait(0.05):
            n += 1
    elapsed = time.monotonic() - t.t0
    assert 0.49 <= elapsed < 0.6  # 50 ticks at 100 Hz: deadlines are t0 + k/100, not sleeps added up
    assert t.missed == 0


def test_late_ticks_are_missed_not_bunched() -> None:
    t = Ticker(100.0)
    assert t.wait(0.05) or t.wait(0.05)
    time.sleep(0.055)  # a step that overran by more than five periods
    assert t.wait(0.05)  # one step now ...
    assert t.missed >= 4
    before = time.monotonic()
    assert t.wait(0.05) or t.wait(0.05)  # ... and the next tick is on the original grid, not immediate
    assert time.monotonic() - before > 0.001
