"""Message builders the stage tests share: the robot's limits and camera, and plain `Received`
messages for the state, map, goal and path channels (episode 0, "e"). Test modules import from here,
never from each other."""

from __future__ import annotations

import numpy as np

from pipeline.stage import Received, received
from stages.common import messages as m

CAMERA = m.CameraMeta(hfov_deg=79.0, height=0.88, min_depth=0.5, max_depth=5.0, floor_y=0.0)
LIMITS = m.LimitsMeta(v_max=0.25, w_max=0.52, radius=0.18)


def state(step: int, pose=(0.0, 0.0, 0.0, 0.0), collided: bool = False, cmd_step: int | None = None,
          acting: bool = False, category: str = "couch") -> Received:
    meta = m.StateMeta(index=0, episode="e", step=step, scene="s", category=category, sim_time=step / 30,
                       done=False, cmd_step=step - 1 if cmd_step is None else cmd_step, collided=collided,
                       acting=acting, limits=LIMITS)
    return received({"pose": np.array(pose, np.float64)}, meta, seq=step)


def grid(free: np.ndarray, seq: int = 1, step: int = -1) -> Received:
    return received({"navigable": free}, m.MapMeta(index=0, episode="e", origin_xz=(0.0, 0.0), px_per_m=20.0,
                                                   step=step), seq=seq)


def goal(kind: str, gid: int = 1, x: float = 0.0, z: float = 0.0, reason: str = "") -> Received:
    return received({}, m.GoalMeta(index=0, episode="e", id=gid, kind=kind, x=x, z=z, reason=reason))


def path(pts: list[tuple[float, float]], gid: int = 1, status: str = "ok", map_step: int = -1,
         bumps: int = 0) -> Received:
    arr = np.zeros((64, 2))
    arr[:len(pts)] = np.reshape(pts, (-1, 2))
    return received({"points": arr}, m.PathMeta(index=0, episode="e", goal_id=gid, status=status, n=len(pts),
                                                map_step=map_step, bumps=bumps, replans=1))
