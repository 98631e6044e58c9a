"""The oscillation watchdog: a robot turning left, right, left, ... without getting anywhere.

RTNav's watchdog (the seed paper's reference agent): 6 of the last 8 actions are left/right flips, for 5 s. Our agent
commands velocities, not discrete actions, so a "turn" here is a run of decision steps in which the
yaw moves one way faster than `min_rate_deg_s` (a new turn starts when the direction changes, or
after `gap_s` without turning); a flip is a turn against the previous one's direction. Turns older
than `memory_s` are forgotten, and a robot that has not turned for `gap_s` is not oscillating. The
watchdog fires when, for `hold_s`, at least `flips` of the last `window` turns were flips and the
robot moved less than `max_travel_m` over that time: a robot that weaves along a corridor while
making progress is left alone.
"""

from __future__ import annotations

import math
from collections import deque
from itertools import pairwise

from pydantic import BaseModel, ConfigDict, Field

from stages.common.robot import wrap


class OscillationConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    window: int = Field(default=8, ge=2)
    flips: int = Field(default=6, ge=1)
    hold_s: float = Field(default=5.0, ge=0)
    min_rate_deg_s: float = Field(default=5.0, gt=0)
    gap_s: float = Field(default=1.0, gt=0)
    memory_s: float = Field(default=15.0, gt=0)
    max_travel_m: float = Field(default=0.5, ge=0)


class OscillationWatchdog:
    """Feed it the pose at every decision step; `update` is True once the robot has oscillated for
    `hold_s`, after which it starts over (so one oscillation is reported once)."""

    def __init__(self, cfg: OscillationConfig | None = None) -> None:
        self.cfg = cfg or OscillationConfig()
        self.reset()

    def reset(self) -> None:
        self.last: tuple[float, float, float, float] | None = None  # (t, x, z, yaw)
        self.turns: deque[tuple[float, int]] = deque(maxlen=self.cfg.window)  # (last turning time, +1/-1)
        self.since: tuple[float, float, float] | None = None  # (t, x, z) when the oscillation began

    def _oscillating(self, now: float) -> bool:
        while self.turns and now - self.turns[0][0] > self.cfg.memory_s:
            self.turns.popleft()
        if not self.turns or now - self.turns[-1][0] > self.cfg.gap_s:
            return False  # not turning now: whatever it did before has stopped
        signs = [s for _, s in self.turns]
        return sum(a != b for a, b in pairwise(signs)) >= self.cfg.flips

    def update(self, t: float, x: float, z: float, yaw: float) -> bool:
        last, self.last = self.last, (t, x, z, yaw)
        if last is None or t <= last[0]:
            return False
        rate = wrap(yaw - last[3]) / (t - last[0])
        if abs(rate) >= math.radians(self.cfg.min_rate_deg_s):
            sign = 1 if rate > 0 else -1
            if self.turns and self.turns[-1][1] == sign and t - self.turns[-1][0] <= self.cfg.gap_s:
                self.turns[-1] = (t, sign)  # the same turn goes on
            else:
                self.turns.append((t, sign))
        if not self._oscillating(t):
            self.since = None
            return False
        if self.since is None:
            self.since = (t, x, z)
            return False
        t0, x0, z0 = self.since
        if math.hypot(x - x0, z - z0) > self.cfg.max_travel_m:
            self.since = (t, x, z)  # weaving, but getting somewhere
            return False
        if t - t0 >= self.cfg.hold_s:
            self.reset()
            return True
        return False
