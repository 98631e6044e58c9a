"""The velocity executor: the path follower's (v, w) on every state, and its escape.

Following, the follower (`follower.py`) tracks the path within the robot's limits; for `recover_s`
after a collision it turns towards the path just ahead and creeps along it; a robot pinned where the
map shows free space (collided states in a row that went nowhere) probes headings off it
(`escape.py`, status `escaping`) before the follower takes over again. Spinning and a blocked start
turn in place at the turn-rate limit; anything else holds still. A command goes out on every state.
"""

from __future__ import annotations

import math
from typing import Literal, assert_never

from pydantic import Field

from stages.common import messages as m
from stages.common.robot import Command
from stages.nav.escape import Escape, EscapeConfig
from stages.nav.executor import Decision, Situation
from stages.nav.follower import FollowerConfig, track


class VelocityConfig(FollowerConfig):
    """`executor: {name: velocity, ...}`: the follower's tuning, the turn after a bump, the escape."""

    name: Literal["velocity"] = "velocity"
    recover_s: float = Field(default=0.4, ge=0)  # after a collision, turn towards the path for this long
    escape: EscapeConfig = EscapeConfig()


class VelocityExecutor:
    def __init__(self, cfg: VelocityConfig) -> None:
        self.cfg = cfg
        self.escape = Escape(cfg.escape)  # pinned against what the map does not show: probe headings off it
        self.recover_until = -math.inf  # on the states' write clock: a new episode lets it run out

    def answers(self, state: m.StateMeta) -> bool:
        return True  # every state

    def reset(self) -> None:
        self.escape.reset()

    def decide(self, at: Situation) -> Decision:
        if at.state.collided:
            self.recover_until = at.now_s + self.cfg.recover_s
        d = self._decide(at)
        if d.status not in ("following", "escaping"):
            self.escape.reset()  # an escape is for the path being followed, never carried over
        return d

    def _decide(self, at: Situation) -> Decision:
        limits, task = at.state.limits, at.task
        match task:
            case "spin":
                return Decision("spinning", command=Command(0.0, limits.w_max))
            case "recover":
                return Decision("recovering", command=Command(0.0, limits.w_max))
            case "stop":
                return Decision("stopped", action="STOP", reason=at.goal.reason if at.goal else "")
            case "follow":
                return self._follow(at)
            case "idle" | "planning" | "unreachable" as held:
                return Decision(held)  # a zero command
        assert_never(task)

    def _follow(self, at: Situation) -> Decision:
        limits = at.state.limits
        t = track(at.pose, at.points, limits.v_max, limits.w_max, self.cfg, bumped=at.now_s < self.recover_until)
        if t.arrived or at.at_goal:
            return Decision("arrived")
        escape = self.escape.update(at.pose, at.state.collided, limits.v_max, limits.w_max)
        if escape is not None:
            return Decision("escaping", command=escape, remaining_m=t.remaining_m)
        return Decision("following", command=t.command, remaining_m=t.remaining_m)
