"""The oscillation watchdog on hand-made pose sequences."""

from __future__ import annotations

import math
from itertools import pairwise

from stages.planning.oscillation import OscillationWatchdog


def run(poses: list[tuple[float, float, float, float]]) -> list[float]:
    """The times at which the watchdog fired."""
    w = OscillationWatchdog()
    return [t for t, x, z, yaw in poses if w.update(t, x, z, yaw)]


def swing(seconds: float, period_s: float = 1.0, speed: float = 0.0) -> list[tuple[float, float, float, float]]:
    """10 Hz poses turning left then right (20 deg/s) every half period, moving at `speed` m/s."""
    out, yaw = [], 0.0
    for k in range(int(seconds * 10)):
        t = 0.1 * k
        yaw += math.radians(2) * (1 if int(t / (period_s / 2)) % 2 == 0 else -1)
        out.append((t, 0.0, -speed * t, yaw))
    return out


def test_turning_back_and_forth_in_place_fires_once_after_the_hold() -> None:
    fired = run(swing(12.0))
    assert len(fired) >= 1 and 5.0 <= fired[0] <= 9.0
    assert all(b - a >= 5.0 for a, b in pairwise(fired))  # starts over after firing


def test_weaving_while_getting_somewhere_is_left_alone() -> None:
    assert run(swing(20.0, speed=0.2)) == []


def test_a_steady_turn_or_slow_corrections_never_fire() -> None:
    spin = [(0.1 * k, 0.0, 0.0, math.radians(3) * k) for k in range(200)]
    assert run(spin) == []
    assert run(swing(40.0, period_s=8.0)) == []  # a flip every 4 s: 6 flips take 24 s, past the memory
    still = [(0.1 * k, 0.0, 0.0, 0.0) for k in range(200)]
    w = swing(4.5)
    assert run(w + [(4.5 + t, x, z, w[-1][3]) for t, x, z, _ in still]) == []  # 8 flips, then it stopped
