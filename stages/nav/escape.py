"""Getting unstuck: a robot pinned against what its map does not show.

Collisions block and never slide (the benchmark's rule), so a robot whose path runs along an
obstacle at a glancing angle can press into it forever: every step has a component into the
blocked side and is refused whole. Replanning does not help when the map has no obstacle there
(a bump is remembered just ahead, not to the side), and the follower keeps facing the same way.
Measured: 3 of the 30 `val_mini` episodes at 43a84c1 (2-5, 2-8, 2-9) spent most of their time
pinned at one pose (4262 and 7032 collisions in two of them).

The rule, as bump-and-turn robots do it: after `stuck_after` collided states that each moved under
`still_m`, with the robot within `pinned_m` of where the first of them was (the follower turns in
place between them: collisions in a row never came, val 2-0 at 5ac576c sat 36 s at one pose, its
heading swinging 10 degrees, with no escape), probe headings off the stuck one (+45, -45, +90,
... degrees): turn in place to the next, drive straight at half speed; `free_m` without a
collision means free (the follower takes over again), a collision first means the next heading.
After the last heading it gives up (the planner's no-progress watchdog decides then).
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field

from stages.common.robot import Command, Pose, wrap


class EscapeConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    stuck_after: int = Field(default=8, ge=1)  # collided states that went nowhere, all within pinned_m
    still_m: float = Field(default=0.005, ge=0)  # a state that moved less than this went nowhere
    pinned_m: float = Field(default=0.05, gt=0)  # the robot left this far from the first of them: not pinned
    offsets_deg: tuple[float, ...] = Field(default=(45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0), min_length=1)
    free_m: float = Field(default=0.15, gt=0)  # driven this far without a collision: out
    aligned_deg: float = Field(default=4.0, gt=0)  # turned to the probe heading within this: drive


DEFAULT_ESCAPE = EscapeConfig()


class Escape:
    """Feed it every state (`update`); it returns the command while it is escaping, else None."""

    def __init__(self, cfg: EscapeConfig = DEFAULT_ESCAPE) -> None:
        self.cfg = cfg
        self.escapes = 0  # escapes begun over the stage's life
        self.reset()

    def reset(self) -> None:
        self.last: Pose | None = None
        self.stuck = 0
        self.pinned_at: tuple[float, float] | None = None  # where the first collision counted in `stuck` was
        self.attempt: int | None = None  # the probe heading in use; None: not escaping
        self.base_yaw = 0.0
        self.driving_from: tuple[float, float] | None = None

    @property
    def active(self) -> bool:
        return self.attempt is not None

    def update(self, pose: Pose, collided: bool, v_max: float, w_max: float) -> Command | None:
        last, self.last = self.last, pose
        moved = math.hypot(pose.x - last.x, pose.z - last.z) if last is not None else math.inf
        went_nowhere = collided and moved < self.cfg.still_m
        if self.attempt is None:
            if self.pinned_at is not None and math.hypot(pose.x - self.pinned_at[0],
                                                         pose.z - self.pinned_at[1]) > self.cfg.pinned_m:
                self.stuck, self.pinned_at = 0, None  # it got away: not pinned
            if went_nowhere:
                self.stuck += 1
                self.pinned_at = self.pinned_at or (pose.x, pose.z)
            if self.stuck < self.cfg.stuck_after:
                return None
            self.attempt, self.base_yaw, self.driving_from = 0, pose.yaw, None
            self.escapes += 1
        if self.driving_from is not None:
            x0, z0 = self.driving_from
            if math.hypot(pose.x - x0, pose.z - z0) >= self.cfg.free_m:
                self._done()
                return None
            if went_nowhere:  # this heading is blocked too: the next one
                self.attempt += 1
                self.driving_from = None
                if self.attempt >= len(self.cfg.offsets_deg):
                    self._done()
                    return None
        if self.driving_from is None:
            err = wrap(self.base_yaw + math.radians(self.cfg.offsets_deg[self.attempt]) - pose.yaw)
            if abs(err) > math.radians(self.cfg.aligned_deg):
                return Command(0.0, math.copysign(w_max, err))
            self.driving_from = (pose.x, pose.z)
        return Command(v_max / 2, 0.0)

    def _done(self) -> None:
        self.attempt, self.driving_from, self.stuck, self.pinned_at = None, None, 0, None
