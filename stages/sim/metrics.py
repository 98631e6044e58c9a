"""ObjectNav metrics: SR, SPL, DTG, SCT, with t* both ways (the seed paper sec. V and its appendix).

- SPL = S * d0 / max(d0, P), d0 the geodesic distance at reset, P the path length travelled.
- SCT = S * t* / max(t, t*), t the wall-clock completion time.
  t* (reference code): d0 / 0.25 m/s, ignoring turns.
  t* (turn aware): the time to follow the shortest path turning in place at the turn-rate limit
  and driving at the speed limit: first the turn onto the path, then each segment and corner.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from stages.sim.kinematics import heading_to, wrap

REFERENCE_SPEED = 0.25


def spl(success: bool, d0: float, path_m: float) -> float:
    if not success:
        return 0.0
    if d0 <= 0:
        return 1.0
    return d0 / max(d0, path_m)


def sct(success: bool, t: float, t_star: float) -> float:
    if not success:
        return 0.0
    if t_star <= 0:
        return 1.0
    return t_star / max(t, t_star)


def t_star_reference(d0: float, speed: float = REFERENCE_SPEED) -> float:
    return d0 / speed


def simplify(points: Sequence[tuple[float, float]], tol: float) -> list[tuple[float, float]]:
    """Ramer-Douglas-Peucker: drop points within `tol` of the line through their neighbours, so a
    staircase of grid cells becomes the straight segments a robot would drive."""
    pts = list(points)
    if len(pts) < 3:
        return pts
    a, b = np.asarray(pts[0]), np.asarray(pts[-1])
    ab = b - a
    n = float(np.hypot(*ab))
    arr = np.asarray(pts[1:-1])
    d = np.hypot(*(arr - a).T) if n == 0 else np.abs(ab[0] * (arr[:, 1] - a[1]) - ab[1] * (arr[:, 0] - a[0])) / n
    i = int(np.argmax(d))
    if d[i] <= tol:
        return [pts[0], pts[-1]]
    left = simplify(pts[: i + 2], tol)
    return left[:-1] + simplify(pts[i + 1 :], tol)


def t_star_turn_aware(path: Sequence[tuple[float, float]], start_yaw: float, v_max: float, w_max: float,
                      tol: float = 0.05) -> float:
    """Seconds to drive `path` (world x, z points, start first) turning in place between segments."""
    pts = simplify(path, tol)
    t, yaw = 0.0, start_yaw
    for (x0, z0), (x1, z1) in itertools.pairwise(pts):
        length = math.hypot(x1 - x0, z1 - z0)
        if length < 1e-9:
            continue
        h = heading_to(x1 - x0, z1 - z0)
        t += abs(wrap(h - yaw)) / w_max + length / v_max
        yaw = h
    return t


@dataclass
class EpisodeMetrics:
    episode_id: str
    scene_id: str
    object_category: str
    success: bool
    spl: float
    dtg_m: float
    sct: float
    sct_turn_aware: float
    completion_s: float
    path_m: float
    collisions: int
    t_star_s: float
    t_star_turn_aware_s: float
    idle_s: float = 0.0  # sim time with no motion commanded
    drive_s: float = 0.0  # ... driving forward
    turn_s: float = 0.0  # ... turning or tilting in place
    stationary_s: float = 0.0  # sim time the pose did not change: the seed paper's idle
    end_reason: str = ""  # "stop" (with the agent's reason: "stop: found", "stop: explored"), "timeout"
    # detection_fps, vlm_calls, ...: the stages that know them add them to the run's episodes.jsonl

    def to_json(self) -> dict:
        return asdict(self)


def score_episode(*, episode_id: str, scene_id: str, object_category: str, called_stop: bool, dtg_m: float,
                  success_distance: float, d0: float, path_m: float, completion_s: float, collisions: int,
                  t_star_turn_aware_s: float, idle_s: float = 0.0, drive_s: float = 0.0,
                  turn_s: float = 0.0, end_reason: str = "", timed_out: bool = False,
                  stationary_s: float = 0.0) -> EpisodeMetrics:
    """Success is Stop called with DTG below the success distance (habitat-lab's definition). An
    episode that ran out of budget ends with an implicit STOP (`timed_out`), as the seed paper's
    reference implementation scores it: a robot already within the success distance succeeds."""
    ok = (called_stop or timed_out) and dtg_m <= success_distance
    t_ref = t_star_reference(d0)
    return EpisodeMetrics(episode_id, scene_id, object_category, ok, spl(ok, d0, path_m), dtg_m,
                          sct(ok, completion_s, t_ref), sct(ok, completion_s, t_star_turn_aware_s), completion_s,
                          path_m, collisions, t_ref, t_star_turn_aware_s, idle_s, drive_s, turn_s, stationary_s,
                          end_reason)


def aggregate(results: Sequence[EpisodeMetrics]) -> dict[str, float | int]:
    """Means over episodes (rates as fractions in [0, 1])."""
    if not results:
        return {"episodes": 0, "success_rate": 0.0, "spl": 0.0, "dtg_m": 0.0, "sct": 0.0, "sct_turn_aware": 0.0}
    return {"episodes": len(results),
            "success_rate": float(np.mean([r.success for r in results])),
            "spl": float(np.mean([r.spl for r in results])),
            "dtg_m": float(np.mean([r.dtg_m for r in results])),
            "sct": float(np.mean([r.sct for r in results])),
            "sct_turn_aware": float(np.mean([r.sct_turn_aware for r in results]))}
