"""The path follower: pure pursuit on a polyline with heading and cross-track terms.

RTNav's real-robot follower: lookahead 0.3-0.9 m growing with the path ahead, heading gain 1.0,
cross-track gain 0.75, turn in place above 50 deg of heading error, within the robot's speed and
turn-rate limits (the sim announces them on every state, so they are arguments, not tuning).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from stages.common.robot import Command, Pose, heading_to, wrap

Point = tuple[float, float]


class FollowerConfig(BaseModel):
    """The follower's tuning (the velocity executor's config extends it)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    lookahead_min: float = Field(default=0.3, gt=0)
    lookahead_max: float = Field(default=0.9, gt=0)
    k_heading: float = 1.0
    k_cross: float = 0.75
    turn_in_place_deg: float = Field(default=50.0, gt=0, le=180)  # heading error above which it turns in place
    arrive_m: float = Field(default=0.1, gt=0)  # the end of the path is reached within this


DEFAULT_FOLLOWER = FollowerConfig()


@dataclass(frozen=True)
class Tracking:
    command: Command
    remaining_m: float  # along the path, from the closest point to its end
    cross_track_m: float  # signed, positive when the path is to the robot's left
    arrived: bool


def _closest(path: np.ndarray, p: np.ndarray) -> tuple[int, float, np.ndarray]:
    """Segment index, its parameter t in [0, 1] and the closest point of the polyline to p."""
    a, b = path[:-1], path[1:]
    ab = b - a
    denom = np.maximum((ab * ab).sum(1), 1e-12)
    t = np.clip(((p - a) * ab).sum(1) / denom, 0.0, 1.0)
    q = a + ab * t[:, None]
    i = int(np.argmin(((q - p) ** 2).sum(1)))
    return i, float(t[i]), q[i]


def _along(path: np.ndarray, i: int, start: np.ndarray, dist: float) -> np.ndarray:
    """The point `dist` metres along the polyline from `start` on segment i."""
    cur = start
    for j in range(i, len(path) - 1):
        nxt = path[j + 1]
        seg = float(np.hypot(*(nxt - cur)))
        if seg >= dist:
            return cur + (nxt - cur) * (dist / seg if seg > 0 else 0.0)
        dist -= seg
        cur = nxt
    return path[-1]


def _locate(path: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, int, np.ndarray, float]:
    """The path (a lone point padded into a segment from p), the segment and point closest to p,
    and the length left from there to the end."""
    if len(path) < 2:
        path = np.vstack([p, path[-1] if len(path) else p])
    i, _, q = _closest(path, p)
    remaining = float(np.hypot(*(path[i + 1] - q))) + float(np.hypot(*np.diff(path[i + 1:], axis=0).T).sum())
    return path, i, q, remaining


def along_path(path: np.ndarray, p: np.ndarray, dist: float) -> tuple[np.ndarray, float]:
    """(the point `dist` metres along the polyline from its point closest to p, the length left
    from that closest point to the end)."""
    path, i, q, remaining = _locate(path, p)
    return _along(path, i, q, dist), remaining


def track(pose: Pose, path: list[Point], v_max: float, w_max: float, cfg: FollowerConfig = DEFAULT_FOLLOWER,
          bumped: bool = False) -> Tracking:
    """The command that follows `path` (world x, z points) from `pose`, within `v_max` and `w_max`.

    `bumped`: the robot just ran into something (it cannot back up, and a blocked step does not
    slide): turn in place towards the path just ahead, then creep along it, round the corner it was
    cutting with its lookahead.
    """
    p = np.array([pose.x, pose.z])
    pts, i, q, remaining = _locate(np.asarray(path, np.float64), p)
    to_end = float(np.hypot(*(pts[-1] - p)))
    if to_end <= cfg.arrive_m or (remaining <= cfg.arrive_m and to_end <= 2 * cfg.arrive_m):
        return Tracking(Command(), 0.0, 0.0, True)
    look = float(np.clip(remaining, cfg.lookahead_min, cfg.lookahead_max))
    if bumped:  # creep along the path's next few centimetres, facing them first: the corner is right here
        near = _along(pts, i, q, min(remaining, cfg.lookahead_min / 2))
        err = wrap(heading_to(float(near[0] - p[0]), float(near[1] - p[1])) - pose.yaw)
        if abs(err) > math.radians(8):
            return Tracking(Command(0.0, math.copysign(min(w_max, abs(err) / 0.2), err)), remaining, 0.0, False)
        return Tracking(Command(v_max / 2, float(np.clip(err / 0.5, -w_max, w_max))), remaining, 0.0, False)
    target = _along(pts, i, q, look)
    d = target - p
    heading_err = wrap(heading_to(float(d[0]), float(d[1])) - pose.yaw)
    left = np.array([-math.cos(pose.yaw), math.sin(pose.yaw)])  # yaw grows to the left, facing -z at 0
    cross = float(np.clip(np.dot(q - p, left), -1.0, 1.0))  # positive when the path is to the left
    if abs(heading_err) > math.radians(cfg.turn_in_place_deg):
        return Tracking(Command(0.0, math.copysign(w_max, heading_err)), remaining, cross, False)
    w = cfg.k_heading * heading_err + cfg.k_cross * cross
    w = float(np.clip(w, -w_max, w_max))
    v = v_max * max(0.0, math.cos(heading_err)) * min(1.0, to_end / cfg.lookahead_min + 0.2)
    return Tracking(Command(min(v, v_max), w), remaining, cross, False)
