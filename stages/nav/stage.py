"""The nav stage: follows the path stage's path to the planner's goal at the state's rate.

Triggered by every `state` (30 Hz in `real`): a `point` goal is followed along the newest path the
path stage (`path_stage.py`, its own process and rate) planned to it, by the path follower; `spin`
turns in place; `stop` sends the STOP action with the planner's reason; `idle` holds still. Nothing
here waits for fast marching: until a path to a new goal arrives the robot holds still
(`planning`). A collision is remembered where it happened and reported on `nav_status`, which the
path stage plans around and the planner reads to choose its next goal. A robot pinned where the
map shows free space (collided states in a row that went nowhere) probes headings off it
(`escape.py`, status `escaping`) before the follower takes over again.

`mode: discrete` drives the same goals with discrete actions instead (`discrete.py`: MoveForward,
TurnLeft, TurnRight, and the escape in actions), as the synchronous baselines do: one action per
state, sent only once the sim has applied the previous one and finished it (`cmd_step`, `acting` on
the state); with nothing to do it sends nothing, and the `sync` world waits. In `sync` run it on a
timer (`rate_hz`), not triggered by the state, so that a new goal is taken up without a new state;
`wait_for_map` holds each action until the path has been planned on a map that folded the frame of
the state it answers, and around every bump so far (a synchronous agent perceives, then acts).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field

from pipeline.stage import Inputs, Out, Outputs, Stage, StageContext, StageParams
from stages.common import messages as m
from stages.common.robot import Command, Pose
from stages.nav.discrete import DiscreteConfig, DiscreteEscape, next_action
from stages.nav.escape import Escape
from stages.nav.follower import FollowerConfig, track
from stages.nav.path_stage import BUMPS_USED


class NavParams(StageParams):
    lookahead_min: float = Field(default=0.3, gt=0)
    lookahead_max: float = Field(default=0.9, gt=0)
    k_heading: float = 1.0
    k_cross: float = 0.75
    turn_in_place_deg: float = Field(default=50.0, gt=0, le=180)
    recover_s: float = Field(default=0.4, ge=0)  # after a collision, turn towards the path for this long
    mode: Literal["velocity", "discrete"] = "velocity"  # (v, w, pitch rate) at the state's rate, or actions
    wait_for_map: bool = False  # discrete: act only on a path planned on the state's frame


class NavStage(Stage):
    Params = NavParams
    reads = {"state": m.STATE, "path": m.PATH, "goal": m.GOAL}
    writes = {"cmd": m.CMD, "nav_status": m.NAV_STATUS}

    def setup(self, ctx: StageContext) -> None:
        self.p: NavParams = ctx.params
        self.recover_until = -math.inf
        self.bumps: list[tuple[float, float]] = []  # where the robot ran into what the map did not show
        self.episode: int | None = None
        self.sent_step = -1  # discrete: the state step of the last action sent
        self.escape = Escape()  # pinned against what the map does not show: probe headings off it
        self.discrete_escape = DiscreteEscape()  # the same, in discrete actions

    def _config(self, limits: m.LimitsMeta) -> FollowerConfig:
        p = self.p
        return FollowerConfig(v_max=limits.v_max, w_max=limits.w_max, lookahead_min=p.lookahead_min,
                              lookahead_max=p.lookahead_max, k_heading=p.k_heading, k_cross=p.k_cross,
                              turn_in_place=math.radians(p.turn_in_place_deg))

    def step(self, inputs: Inputs) -> Outputs | None:
        state, goal_msg, path_msg = inputs["state"], inputs["goal"], inputs["path"]
        if state is None or state.meta.done:
            return None
        s: m.StateMeta = state.meta
        x, z, yaw, pitch = (float(v) for v in state.arrays["pose"])
        pose = Pose(x, z, yaw, pitch)
        if s.index != self.episode:
            self.episode, self.bumps, self.sent_step = s.index, [], -1
            self.escape.reset()
            self.discrete_escape.reset()
        discrete = self.p.mode == "discrete"
        if discrete and (s.acting or s.cmd_step < self.sent_step or s.step <= self.sent_step):
            return None  # the last action is not applied and done yet, or this state was answered
        now_s = state.write_ns / 1e9
        if s.collided:  # the map missed an obstacle: remember it just ahead, for the path stage
            ahead = s.limits.radius + 0.1
            self.bumps.append((round(x - math.sin(yaw) * ahead, 3), round(z - math.cos(yaw) * ahead, 3)))
            self.recover_until = now_s + self.p.recover_s
        goal: m.GoalMeta | None = goal_msg.meta if goal_msg is not None and goal_msg.meta.index == s.index else None
        path: m.PathMeta | None = None
        if path_msg is not None and goal is not None and path_msg.meta.index == s.index \
                and path_msg.meta.goal_id == goal.id:
            path = path_msg.meta
        if discrete and self.p.wait_for_map and goal is not None and goal.kind == "point" and (
                path is None or path.map_step < s.step or path.bumps < len(self.bumps)):
            return None  # no path yet that has seen this state's frame and every bump
        cmd, action, reason = Command(), None, ""
        status, remaining = "idle", 0.0
        if goal is not None and goal.kind == "spin":
            cmd, status = Command(0.0, s.limits.w_max), "spinning"
        elif goal is not None and goal.kind == "stop":
            action, reason, status = "STOP", goal.reason, "stopped"
        elif goal is not None and goal.kind == "point":
            if path is None:
                status = "planning"  # hold still: the path stage has not planned to this goal yet
            elif path.status == "start blocked":
                # standing in what the map calls an obstacle: turn in place to see it again
                cmd, status = Command(0.0, s.limits.w_max), "recovering"
            elif path.status == "unreachable" or path.n == 0:
                status = "unreachable"
            else:
                points = [(float(a), float(b)) for a, b in path_msg.arrays["points"][:path.n]]
                at_goal = math.hypot(goal.x - x, goal.z - z) <= goal.tolerance_m
                if discrete:
                    action, remaining = next_action(pose, points, DiscreteConfig())
                    status = "arrived" if action is None or at_goal else "following"
                    action = None if at_goal else action
                    if action is not None:
                        action = self.discrete_escape.update(pose, action)
                        status = "escaping" if self.discrete_escape.attempt is not None else status
                else:
                    t = track(pose, points, self._config(s.limits), bumped=now_s < self.recover_until)
                    escape = None if t.arrived or at_goal else self.escape.update(
                        pose, s.collided, s.limits.v_max, s.limits.w_max)
                    if t.arrived or at_goal:
                        status = "arrived"
                    elif escape is not None:
                        cmd, status, remaining = escape, "escaping", t.remaining_m
                    else:
                        cmd, status, remaining = t.command, "following", t.remaining_m
        if status not in ("following", "escaping"):
            self.escape.reset()  # an escape is for the path being followed, never carried over
            self.discrete_escape.reset()
        tag = {"index": s.index, "episode": s.episode}
        out: Outputs = {"nav_status": Out({}, m.NavStatusMeta(
            **tag, goal_id=goal.id if goal else -1, state=status, remaining_m=round(remaining, 3),
            replans=path.replans if path else 0, bump_count=len(self.bumps), bumps=self.bumps[-BUMPS_USED:]))}
        if discrete and action is None and status in ("spinning", "recovering"):
            action = "TURN_LEFT"
        if discrete and action is None:
            return out  # nothing to do: no action (the `sync` world waits for one)
        if discrete:
            self.sent_step = s.step
        out["cmd"] = Out({"cmd": np.array([cmd.v, cmd.w, cmd.pitch_rate])},
                         m.CmdMeta(step=s.step, index=s.index, action=action, reason=reason))
        return out
