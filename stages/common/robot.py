"""The robot: pose, velocity command, limits, and the angle conventions (Habitat's).

y is up, the agent faces -z at yaw 0, positive yaw turns left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

DT = 1.0 / 30.0  # the world's step: the sim integrates commands at 30 Hz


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


@dataclass(frozen=True)
class RobotLimits:
    """What the robot can do; the sim announces its limits in every `state` message."""

    v_max: float = 0.25  # m/s, the speed of MoveForward
    w_max: float = math.radians(30)  # rad/s, the rate of TurnLeft/Right
    radius: float = 0.18  # m


def forward(yaw: float) -> tuple[float, float]:
    """Unit (dx, dz) the agent faces at `yaw`."""
    return -math.sin(yaw), -math.cos(yaw)


def heading_to(dx: float, dz: float) -> float:
    """The yaw that faces along (dx, dz)."""
    return math.atan2(-dx, -dz)


def wrap(a: float) -> float:
    """Angle in (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))
