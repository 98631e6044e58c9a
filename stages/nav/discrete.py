"""The discrete-action executor: a planned path as MoveForward / TurnLeft / TurnRight actions.

What the synchronous baselines drive with (habitat's action space: 0.25 m steps, 30 deg turns).
`next_action` gives the next action from the pose: turn towards the point `lookahead_m` along the
path while it lies more than half a turn off the heading (so a turn never overshoots by more than it
corrects), else step forward; None once the path's end is within `arrive_m`.

`DiscreteEscape` is the velocity escape's rule (escape.py) in actions: a MoveForward that went
nowhere (collisions block, never slide: a path along an obstacle at a glancing angle, with headings
in 30 deg steps, can be refused step after step) starts probing headings off the blocked one, one
turn, then the other way, then two turns ..., a MoveForward at each, until one gets through.

`DiscreteExecutor` sends one action per state, only once the sim has applied the previous one and
finished it (`cmd_step`, `acting` on the state); with nothing to do it sends nothing, and the `sync`
world waits. Spinning and a blocked start are TurnLeft. `wait_for_map` holds each action until the
path has been planned on a map that folded the frame of the state it answers, and around every bump
so far (a synchronous agent perceives, then acts).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal, assert_never

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from stages.common import messages as m
from stages.common.robot import Command, Pose, heading_to, wrap
from stages.nav.executor import Decision, Situation
from stages.nav.follower import along_path

Point = tuple[float, float]


class DiscreteEscapeConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    still_m: float = Field(default=0.02, ge=0)  # a MoveForward that travelled less than this was blocked
    offsets: tuple[int, ...] = Field(default=(1, -1, 2, -2, 3, -3, 6), min_length=1)  # probe headings, in turns
    # off the blocked one


class DiscreteConfig(BaseModel):
    """`executor: {name: discrete, ...}`: the actions' geometry, the pacing, the escape."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Literal["discrete"] = "discrete"
    wait_for_map: bool = False  # act only on a path planned on the state's frame and around every bump
    turn_deg: float = Field(default=30.0, gt=0)  # what one TurnLeft/TurnRight turns (the sim's primitive)
    forward_m: float = Field(default=0.25, gt=0)  # what one MoveForward travels
    lookahead_m: float = Field(default=0.5, gt=0)
    arrive_m: float = Field(default=0.2, gt=0)  # within this of the path's end: arrived (under one step's length)
    escape: DiscreteEscapeConfig = DiscreteEscapeConfig()
    per_frame: bool = False  # one action per new path message (one loop), hold_action when nothing to do
    hold_action: Literal["TURN_LEFT", "IDLE"] = "TURN_LEFT"  # per_frame: the action of a loop with nothing to do


DEFAULT_DISCRETE = DiscreteConfig()


def next_action(pose: Pose, path: list[Point], cfg: DiscreteConfig = DEFAULT_DISCRETE) -> tuple[str | None, float]:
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


class DiscreteEscape:
    """Feed it the path's action before each one sent (`update`); it returns the action to send."""

    def __init__(self, cfg: DiscreteConfig = DEFAULT_DISCRETE) -> None:
        self.cfg = cfg
        self.escapes = 0  # escapes begun over its life
        self.reset()

    def reset(self) -> None:
        self.sent: tuple[str, float, float] | None = None  # the last action sent and where it was sent from
        self.attempt: int | None = None  # the probe heading in use; None: not escaping
        self.base_yaw = 0.0

    def update(self, pose: Pose, planned: str) -> str:
        last, offsets = self.sent, self.cfg.escape.offsets
        blocked = last is not None and last[0] == "MOVE_FORWARD" and math.hypot(
            pose.x - last[1], pose.z - last[2]) < self.cfg.escape.still_m
        if self.attempt is None:
            if not blocked:
                return self._send(planned, pose)
            self.attempt, self.base_yaw = 0, pose.yaw
            self.escapes += 1
        elif last is not None and last[0] == "MOVE_FORWARD":
            if not blocked:  # through: the path's actions again
                self.attempt = None
                return self._send(planned, pose)
            self.attempt += 1
            if self.attempt >= len(offsets):  # every heading tried: the planner's watchdogs decide
                self.attempt = None
                return self._send(planned, pose)
        turn = math.radians(self.cfg.turn_deg)
        err = wrap(self.base_yaw + offsets[self.attempt] * turn - pose.yaw)
        if abs(err) > turn / 2:
            return self._send("TURN_LEFT" if err > 0 else "TURN_RIGHT", pose)
        return self._send("MOVE_FORWARD", pose)

    def _send(self, action: str, pose: Pose) -> str:
        self.sent = (action, pose.x, pose.z)
        return action


class DiscreteExecutor:
    def __init__(self, cfg: DiscreteConfig) -> None:
        self.cfg = cfg
        self.escape = DiscreteEscape(cfg)
        self.sent_step = -1  # the state step of the last action sent
        self.loop_step = -1  # per_frame: the map step of the last path acted on
        self.last_forward: tuple[float, float] | None = None  # per_frame: where the last MoveForward started

    def answers(self, state: m.StateMeta) -> bool:
        """False while the last action is not applied and done yet, and for a state already answered."""
        return not (state.acting or state.cmd_step < self.sent_step or state.step <= self.sent_step)

    def reset(self) -> None:
        self.sent_step = -1
        self.loop_step = -1
        self.last_forward = None
        self.escape.reset()

    def take_bump(self, pose: Pose) -> bool:
        """per_frame: whether the last action was a MoveForward that fell short of its length (blocked);
        said once per action."""
        start, self.last_forward = self.last_forward, None
        if start is None:
            return False
        return math.hypot(pose.x - start[0], pose.z - start[1]) < self.cfg.forward_m - self.cfg.escape.still_m

    def decide(self, at: Situation) -> Decision | None:
        if self.cfg.per_frame:
            return self._per_frame(at)
        path = at.path
        if self.cfg.wait_for_map and at.goal is not None and at.goal.kind == "point" and (
                path is None or path.map_step < at.state.step or path.bumps < at.bumps):
            return None  # no path yet that has seen this state's frame and every bump
        d = self._decide(at)
        if d.status not in ("following", "escaping"):
            self.escape.reset()  # an escape is for the path being followed, never carried over
        if d.send:
            self.sent_step = at.state.step
        return d

    def _per_frame(self, at: Situation) -> Decision | None:
        """One action for each new loop (a new path message); hold_action when there is nothing to do."""
        if at.path is None or at.path.map_step <= self.loop_step:
            return None  # no new loop: this path was acted on already (or none for this goal yet)
        self.loop_step = at.path.map_step
        d = self._decide(at)
        if d.status not in ("following", "escaping"):
            self.escape.reset()
        if not d.send:
            d = dataclasses.replace(d, send=True, action=self.cfg.hold_action)
        self.sent_step = at.state.step
        self.last_forward = (at.pose.x, at.pose.z) if d.action == "MOVE_FORWARD" else None
        return d

    def _decide(self, at: Situation) -> Decision:
        w_max, task = at.state.limits.w_max, at.task
        match task:
            case "spin":
                return Decision("spinning", command=Command(0.0, w_max), action="TURN_LEFT")
            case "recover":
                return Decision("recovering", command=Command(0.0, w_max), action="TURN_LEFT")
            case "stop":
                return Decision("stopped", action="STOP", reason=at.goal.reason if at.goal else "")
            case "follow":
                return self._follow(at)
            case "idle" | "planning" | "unreachable" as held:
                return Decision(held, send=False)  # nothing to do: no action (the `sync` world waits for one)
        assert_never(task)

    def _follow(self, at: Situation) -> Decision:
        action, remaining = next_action(at.pose, at.points, self.cfg)
        if action is None or at.at_goal:
            return Decision("arrived", send=False, remaining_m=remaining)
        action = self.escape.update(at.pose, action)
        status = "escaping" if self.escape.attempt is not None else "following"
        return Decision(status, action=action, remaining_m=remaining)
