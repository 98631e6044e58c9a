"""Discrete actions of synchronous agents as velocity primitives held until done (Habitat's action space).

MoveForward: 0.25 m/s until 0.25 m travelled. TurnLeft/Right: 30 deg/s until 30 deg. LookUp/Down:
30 deg/s until 30 deg. Stop ends the episode, Idle is (0, 0, 0). A primitive also ends on a stall
(less than 1 mm of progress in 1 s) or after 10 s. The last step of a primitive is shortened so
that it ends exactly on its amount.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from stages.sim.kinematics import DT, Command, Pose, wrap

MOVE_SPEED = 0.25
MOVE_AMOUNT = 0.25
TURN_RATE = math.radians(30)
TURN_AMOUNT = math.radians(30)
STALL_S, STALL_M, STALL_RAD = 1.0, 0.001, math.radians(0.1)
CAP_S = 10.0


class Action(Enum):
    STOP = 0
    MOVE_FORWARD = 1
    TURN_LEFT = 2
    TURN_RIGHT = 3
    LOOK_UP = 4
    LOOK_DOWN = 5
    IDLE = 6


@dataclass
class Primitive:
    """One discrete action being executed; ask `command()` every sim step until it returns None."""

    action: Action
    start: Pose
    elapsed: float = 0.0
    travelled: float = 0.0
    turned: float = 0.0
    stall_mark: tuple[float, float] = (0.0, 0.0)  # (time, progress) at the last real progress
    last: Pose | None = None
    ended: str | None = None

    def command(self, pose: Pose, moved_m: float) -> Command | None:
        """The command for the next step, given the pose after the previous one and what it moved."""
        if self.last is not None:
            self.elapsed += DT
            self.travelled += moved_m
            self.turned += abs(wrap(pose.yaw - self.last.yaw)) + abs(pose.pitch - self.last.pitch)
        self.last = pose
        a = self.action
        if a in (Action.STOP, Action.IDLE):
            self.ended = "done"
            return None
        if self.elapsed >= CAP_S:
            self.ended = "cap"
            return None
        moving = a is Action.MOVE_FORWARD
        progress = self.travelled if moving else self.turned
        if progress >= (MOVE_AMOUNT if moving else TURN_AMOUNT) - 1e-9:
            self.ended = "done"
            return None
        if progress - self.stall_mark[1] >= (STALL_M if moving else STALL_RAD):
            self.stall_mark = (self.elapsed, progress)
        elif self.elapsed - self.stall_mark[0] >= STALL_S:  # blocked by a wall, or at the pitch limit
            self.ended = "stall"
            return None
        if moving:
            return Command(v=min(MOVE_SPEED, (MOVE_AMOUNT - self.travelled) / DT))
        rate = min(TURN_RATE, (TURN_AMOUNT - self.turned) / DT)
        if a is Action.TURN_LEFT:
            return Command(w=rate)
        if a is Action.TURN_RIGHT:
            return Command(w=-rate)
        if a is Action.LOOK_UP:
            return Command(pitch_rate=rate)
        return Command(pitch_rate=-rate)
