"""Robot kinematics: (v, w, pitch rate) integrated at a fixed step; collisions block, never slide.

Conventions follow Habitat: y is up, the agent faces -z at yaw 0, positive yaw turns left.
A step whose motion would leave the navigable area is shortened to the last navigable point on
its segment (no sliding along the wall) and flagged as a collision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from stages.sim.navgrid import NavGrid

DT = 1.0 / 30.0
PITCH_LIMITS = (-math.radians(60), math.radians(60))


@dataclass(frozen=True)
class Pose:
    x: float
    z: float
    yaw: float = 0.0  # radians, 0 faces -z, positive turns left
    pitch: float = 0.0  # camera pitch, radians, positive looks up


@dataclass(frozen=True)
class Command:
    v: float = 0.0  # m/s forward
    w: float = 0.0  # rad/s, positive turns left
    pitch_rate: float = 0.0  # rad/s, positive tilts the camera up


IDLE = Command()


def forward(yaw: float) -> tuple[float, float]:
    """Unit (dx, dz) the agent faces at `yaw`."""
    return -math.sin(yaw), -math.cos(yaw)


def heading_to(dx: float, dz: float) -> float:
    """The yaw that faces along (dx, dz)."""
    return math.atan2(-dx, -dz)


def wrap(a: float) -> float:
    """Angle in (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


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
