"""The discrete-action executor: a planned path as MoveForward / TurnLeft / TurnRight actions.

What the synchronous baselines drive with (habitat's action space, ANCHORS sec. 1: 0.25 m steps,
30 deg turns). Each call gives the next action from the pose: turn towards the point `lookahead_m`
along the path while it lies more than half a turn off the heading (so a turn never overshoots by
more than it corrects), else step forward; None once the path's end is within `arrive_m`.

`DiscreteEscape` is the velocity escape's rule (escape.py) in actions: a MoveForward that went
nowhere (collisions block, never slide: a path along an obstacle at a glancing angle, with headings
in 30 deg steps, can be refused step after step) starts probing headings off the blocked one, one
turn, then the other way, then two turns ..., a MoveForward at each, until one gets through.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from stages.common.robot import Pose, heading_to, wrap
from stages.nav.follower import along_path

Point = tuple[float, float]


@dataclass(frozen=True)
class DiscreteConfig:
    turn_deg: float = 30.0  # what one TurnLeft/TurnRight turns (the sim's primitive)
    forward_m: float = 0.25  # what one MoveForward travels
    lookahead_m: float = 0.5
    arrive_m: float = 0.2  # within this of the path's end: arrived (under one step's length)


def next_action(pose: Pose, path: list[Point], cfg: DiscreteConfig = DiscreteConfig()) -> tuple[str | None, float]:
    """(the action, the path length left), the action None when arrived."""
    pts = np.asarray(path, np.float64)
    p = np.array([pose.x, pose.z])
    if len(pts) == 0 or float(np.hypot(*(pts[-1] - p))) <= cfg.arrive_m:
        return None, 0.0
    target, remaining = along_path(pts, p, cfg.lookahead_m)
    err = wrap(heading_to(float(target[0] - p[0]), float(target[1] - p[1])) - pose.yaw)
    if abs(err) > math.radians(cfg.turn_deg) / 2:
        return ("TURN_LEFT" if err > 0 else "TURN_RIGHT"), remaining
    return "MOVE_FORWARD", remaining


@dataclass(frozen=True)
class DiscreteEscapeConfig:
    still_m: float = 0.02  # a MoveForward that travelled less than this was blocked
    offsets: tuple[int, ...] = (1, -1, 2, -2, 3, -3, 6)  # probe headings, in turns off the blocked one


@dataclass
class DiscreteEscape:
    """Feed it the path's action before each one sent (`update`); it returns the action to send."""

    cfg: DiscreteEscapeConfig = field(default_factory=DiscreteEscapeConfig)
    turn_deg: float = DiscreteConfig.turn_deg
    escapes: int = 0  # escapes begun over its life
    sent: tuple[str, float, float] | None = None  # the last action sent and where it was sent from
    attempt: int | None = None  # the probe heading in use; None: not escaping
    base_yaw: float = 0.0

    def reset(self) -> None:
        self.sent, self.attempt = None, None

    def update(self, pose: Pose, planned: str) -> str:
        last = self.sent
        blocked = last is not None and last[0] == "MOVE_FORWARD" and math.hypot(
            pose.x - last[1], pose.z - last[2]) < self.cfg.still_m
        if self.attempt is None:
            if not blocked:
                return self._send(planned, pose)
            self.attempt, self.base_yaw = 0, pose.yaw
            self.escapes += 1
        elif last is not None and last[0] == "MOVE_FORWARD":
            if not blocked:  # through: the path's actions again
                self.attempt = None
                return self._send(planned, pose)
            self.attempt += 1
            if self.attempt >= len(self.cfg.offsets):  # every heading tried: the planner's watchdogs decide
                self.attempt = None
                return self._send(planned, pose)
        turn = math.radians(self.turn_deg)
        err = wrap(self.base_yaw + self.cfg.offsets[self.attempt] * turn - pose.yaw)
        if abs(err) > turn / 2:
            return self._send("TURN_LEFT" if err > 0 else "TURN_RIGHT", pose)
        return self._send("MOVE_FORWARD", pose)

    def _send(self, action: str, pose: Pose) -> str:
        self.sent = (action, pose.x, pose.z)
        return action
