"""Robot kinematics: (v, w, pitch rate) integrated at a fixed step; collisions block, never slide.

Conventions follow Habitat: y is up, the agent faces -z at yaw 0, positive yaw turns left.
A step whose motion would leave the navigable area is shortened to the last navigable point on
its segment (no sliding along the wall) and flagged as a collision.
"""

from __future__ import annotations

import math
from dataclasses import replace

from stages.common.navgrid import NavGrid
from stages.common.robot import DT, IDLE, Command, Pose, forward, heading_to, wrap

__all__ = ["DT", "IDLE", "PITCH_LIMITS", "Command", "Pose", "forward", "heading_to", "step", "wrap"]

PITCH_LIMITS = (-math.radians(60), math.radians(60))


def step(pose: Pose, cmd: Command, grid: NavGrid, dt: float = DT) -> tuple[Pose, bool, float]:
    """Integrate one step; returns (new pose, collided, metres travelled)."""
    yaw = wrap(pose.yaw + cmd.w * dt)
    pitch = min(max(pose.pitch + cmd.pitch_rate * dt, PITCH_LIMITS[0]), PITCH_LIMITS[1])
    dist = cmd.v * dt
    if dist == 0.0:
        return replace(pose, yaw=yaw, pitch=pitch), False, 0.0
    fx, fz = forward(0.5 * (pose.yaw + yaw) if abs(yaw - pose.yaw) < math.pi else yaw)
    tx, tz = pose.x + fx * dist, pose.z + fz * dist
    if grid.navigable(tx, tz):
        return Pose(tx, tz, yaw, pitch), False, abs(dist)
    lo, hi = 0.0, 1.0  # the farthest navigable fraction of the segment
    if not grid.navigable(pose.x, pose.z):
        return replace(pose, yaw=yaw, pitch=pitch), True, 0.0
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        if grid.navigable(pose.x + fx * dist * mid, pose.z + fz * dist * mid):
            lo = mid
        else:
            hi = mid
    nx, nz = pose.x + fx * dist * lo, pose.z + fz * dist * lo
    return Pose(nx, nz, yaw, pitch), True, abs(dist) * lo
