"""What drives the robot along a path: the nav stage's executors, behind one small interface.

Two implement it: `velocity.py` (the path follower's (v, w) on every state, with its escape) and
`discrete.py` (MoveForward / TurnLeft / TurnRight, one per finished action, as the synchronous
baselines drive). The nav stage keeps what both share (this episode's goal and the path to it, the
bumps it reports) and hands each state to its executor:

    answers(state)       is this state one to act on at all? False: the stage publishes nothing and
                         remembers nothing of it (a discrete action is still being carried out)
    decide(situation)    the status and the command; None holds (publishes nothing this step)
    reset()              a new episode

`Situation.task` says what the goal and the path ask for, so that each executor only says how it
does each task.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Protocol

from stages.common import messages as m
from stages.common.robot import IDLE, Command, Pose

Point = tuple[float, float]
NavState = Literal["idle", "planning", "following", "arrived", "unreachable", "recovering", "escaping", "spinning",
                   "stopped"]
Task = Literal["idle", "spin", "stop", "planning", "recover", "unreachable", "follow"]


@dataclass(frozen=True)
class Situation:
    """What the stage knows at a state."""

    state: m.StateMeta
    pose: Pose
    now_s: float  # the state's write time
    goal: m.GoalMeta | None  # this episode's goal; None before the planner's first
    path: m.PathMeta | None  # the path stage's path to that goal; None until it has planned one
    points: list[Point] = field(default_factory=list)  # that path's points
    bumps: int = 0  # collisions remembered this episode, this state's included

    @property
    def task(self) -> Task:
        """What the goal asks for, given the path to it: `follow` the points, or one of the others."""
        g, p = self.goal, self.path
        if g is None or g.kind == "idle":
            return "idle"
        if g.kind in ("spin", "stop"):
            return g.kind
        if p is None:
            return "planning"  # hold still: the path stage has not planned to this goal yet
        if p.status == "start blocked":
            return "recover"  # standing in what the map calls an obstacle: turn in place to see it again
        if p.status == "unreachable" or p.n == 0:
            return "unreachable"
        return "follow"

    @property
    def at_goal(self) -> bool:
        g = self.goal
        return g is not None and math.hypot(g.x - self.pose.x, g.z - self.pose.z) <= g.tolerance_m


@dataclass(frozen=True)
class Decision:
    """One step's answer: the status nav reports and the command it writes (unless `send` is False:
    none at all, and the `sync` world waits for one)."""

    status: NavState
    send: bool = True
    command: Command = IDLE  # the (v, w, pitch rate) array
    action: m.Action | None = None  # a discrete action instead
    reason: str = ""  # a STOP's reason
    remaining_m: float = 0.0  # along the path


class Executor(Protocol):
    def answers(self, state: m.StateMeta) -> bool: ...

    def decide(self, at: Situation) -> Decision | None: ...

    def reset(self) -> None: ...
