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
    assert elapsed >= 0.49  # never early: deadlines are t0 + k/100
    # ... and never drifting: every period that passed was a tick or a counted miss (a loaded machine
    # may make some late), not sleeps added up
    assert 50 + t.missed >= int(elapsed * 100) - 1


def test_late_ticks_are_missed_not_bunched() -> None:
    t = Ticker(100.0)
    assert t.wait(0.05) or t.wait(0.05)
    time.sleep(0.055)  # a step that overran by more than five periods
    assert t.wait(0.05)  # one step now ...
    assert t.missed >= 4
    before = time.monotonic()
    assert t.wait(0.05) or t.wait(0.05)  # ... and the next tick is on the original grid, not immediate
    assert time.monotonic() - before > 0.001
