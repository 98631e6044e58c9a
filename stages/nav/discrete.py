"""The discrete-action executor: a planned path as MoveForward / TurnLeft / TurnRight actions.

What the synchronous baselines drive with (habitat's action space, ANCHORS sec. 1: 0.25 m steps,
30 deg turns). Each call gives the next action from the pose: turn towards the point `lookahead_m`
along the path while it lies more than half a turn off the heading (so a turn never overshoots by
more than it corrects), else step forward; None once the path's end is within `arrive_m`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
