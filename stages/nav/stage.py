"""The nav stage: follows the planner's goal on the mapper's navigable map at the state's rate.

Triggered by every `state` (30 Hz in `real`): a `point` goal is planned by fast marching on the
newest map (again when the goal moves, when the path runs into newly seen obstacles, and at most
every `replan_s` as the map grows) and tracked by the path follower; `spin` turns in place; `stop`
sends the STOP action with the planner's reason; `idle` holds still. It reports what it is doing on
`nav_status`, which the planner reads to choose its next goal.

`mode: discrete` drives the same goals with discrete actions instead (`discrete.py`: MoveForward,
TurnLeft, TurnRight), as the synchronous baselines do: one action per state, sent only once the
sim has applied the previous one and finished it (`cmd_step`, `acting` on the state); with nothing
to do it sends nothing, and the `sync` world waits. In `sync` run it on a timer (`rate_hz`), not
triggered by the state, so that a new goal is taken up without a new state; `wait_for_map` holds
each action until the map has folded the frame of the state it answers (a synchronous agent
perceives, then acts).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field

from pipeline.stage import Inputs, Out, Outputs, Received, Stage, StageContext, StageParams
from stages.common import messages as m
from stages.common.robot import Command, Pose
from stages.nav.discrete import DiscreteConfig, next_action
from stages.nav.follower import FollowerConfig, track
from stages.nav.pathing import MapFrame, plan_path


class NavParams(StageParams):
    lookahead_min: float = Field(default=0.3, gt=0)
    lookahead_max: float = Field(default=0.9, gt=0)
    k_heading: float = 1.0
    k_cross: float = 0.75
    turn_in_place_deg: float = Field(default=50.0, gt=0, le=180)
    replan_s: float = Field(default=1.0, gt=0)  # replan at most this often as the map grows
    clearance_m: float = Field(default=0.1, ge=0)  # room kept beyond the map's own dilation by the radius
    recover_s: float = Field(default=0.4, ge=0)  # after a collision, turn towards the path for this long
    goal_moved_m: float = Field(default=0.25, gt=0)  # a goal moved further than this is a new plan
    bump_replan_s: float = Field(default=0.5, ge=0)  # collisions replan at most this often
    mode: Literal["velocity", "discrete"] = "velocity"  # (v, w, pitch rate) at the state's rate, or actions
    wait_for_map: bool = False  # discrete: act only on a map that has seen the state's frame


class NavStage(Stage):
    Params = NavParams
    reads = {"state": m.STATE, "map": m.MAP.only("navigable"), "goal": m.GOAL}
    writes = {"cmd": m.CMD, "nav_status": m.NAV_STATUS}

    def setup(self, ctx: StageContext) -> None:
        self.p: NavParams = ctx.params
        self.path: list[tuple[float, float]] | None = None
        self.plan_for: tuple[int, float, float] | None = None  # (goal id, x, z) the path was planned to
        self.planned_at = -math.inf
        self.planned_map_seq = -1
        self.replans = 0
        self.why = ""
        self.recover_until = -math.inf
        self.bump_planned_at = -math.inf
        self.bumps: list[tuple[float, float]] = []  # where the robot ran into what the map did not show
        self.episode: int | None = None
        self.sent_step = -1  # discrete: the state step of the last action sent

    def _config(self, limits: m.LimitsMeta) -> FollowerConfig:
        p = self.p
        return FollowerConfig(v_max=limits.v_max, w_max=limits.w_max, lookahead_min=p.lookahead_min,
                              lookahead_max=p.lookahead_max, k_heading=p.k_heading, k_cross=p.k_cross,
                              turn_in_place=math.radians(p.turn_in_place_deg))

    def _needs_plan(self, goal: m.GoalMeta, grid: Received, now_s: float) -> bool:
        if self.plan_for is None or self.plan_for[0] != goal.id:
            return True
        if math.hypot(goal.x - self.plan_for[1], goal.z - self.plan_for[2]) > self.p.goal_moved_m:
            return True
        return grid.seq != self.planned_map_seq and now_s - self.planned_at >= self.p.replan_s

    def _without_bumps(self, navigable: np.ndarray, frame: MapFrame, radius: float) -> np.ndarray:
        if not self.bumps:
            return navigable
        free = navigable.copy()
        k = math.ceil(radius * frame.px_per_m)  # the obstacle point dilated by the robot's radius
        for b in self.bumps[-50:]:
            r, c = frame.px(b)
            rr, cc = np.ogrid[max(0, r - k):r + k + 1, max(0, c - k):c + k + 1]
            disc = (rr - r) ** 2 + (cc - c) ** 2 <= k * k
            free[max(0, r - k):r + k + 1, max(0, c - k):c + k + 1][disc] = False
        return free

    def step(self, inputs: Inputs) -> Outputs | None:
        state, goal_msg, grid = inputs["state"], inputs["goal"], inputs["map"]
        if state is None or state.meta.done:
            return None
        s: m.StateMeta = state.meta
        x, z, yaw, pitch = (float(v) for v in state.arrays["pose"])
        pose = Pose(x, z, yaw, pitch)
        if s.index != self.episode:
            self.episode, self.bumps, self.path, self.plan_for, self.sent_step = s.index, [], None, None, -1
        discrete = self.p.mode == "discrete"
        if discrete and (s.acting or s.cmd_step < self.sent_step or s.step <= self.sent_step):
            return None  # the last action is not applied and done yet, or this state was answered
        if discrete and self.p.wait_for_map and (grid is None or grid.meta.index != s.index
                                                 or grid.meta.step < s.step):
            return None  # the map has not folded this state's frame yet
        now_s = state.write_ns / 1e9
        if s.collided:  # the map missed an obstacle: remember it just ahead, and plan around it
            ahead = s.limits.radius + 0.1
            self.bumps.append((x - math.sin(yaw) * ahead, z - math.cos(yaw) * ahead))
            self.recover_until = now_s + self.p.recover_s
            # not on every 30 Hz step of a long scrape; a discrete action is one step: always
            if discrete or now_s - self.bump_planned_at >= self.p.bump_replan_s:
                self.plan_for, self.bump_planned_at = None, now_s
        goal: m.GoalMeta | None = goal_msg.meta if goal_msg is not None and goal_msg.meta.index == s.index else None
        cmd, action, reason = Command(), None, ""
        status, remaining = "idle", 0.0
        if goal is not None and goal.kind == "spin":
            cmd, status = Command(0.0, s.limits.w_max), "spinning"
        elif goal is not None and goal.kind == "stop":
            action, reason, status = "STOP", goal.reason, "stopped"
        elif goal is not None and goal.kind == "point" and grid is not None and grid.meta.index == s.index:
            if self._needs_plan(goal, grid, now_s):
                frame = MapFrame(grid.arrays["navigable"].shape[0], grid.meta.px_per_m, grid.meta.origin_xz)
                free = self._without_bumps(np.asarray(grid.arrays["navigable"]), frame, s.limits.radius)
                self.path, self.why = plan_path(free, frame, (x, z), (goal.x, goal.z), clearance_m=self.p.clearance_m)
                if self.path is None and self.bumps:  # the remembered bumps may wall the robot in: forget them
                    self.bumps = []
                    self.path, self.why = plan_path(np.asarray(grid.arrays["navigable"]), frame, (x, z),
                                                    (goal.x, goal.z), clearance_m=self.p.clearance_m)
                self.plan_for, self.planned_at, self.planned_map_seq = (goal.id, goal.x, goal.z), now_s, grid.seq
                self.replans += 1
            if self.path is None and self.why == "start blocked":
                # standing in what the map calls an obstacle: turn in place to see it again, plan anew
                cmd, status = Command(0.0, s.limits.w_max), "recovering"
                self.plan_for = None
            elif self.path is None:
                status = "unreachable"
            else:
                at_goal = math.hypot(goal.x - x, goal.z - z) <= goal.tolerance_m
                if discrete:
                    action, remaining = next_action(pose, self.path, DiscreteConfig())
                    status = "arrived" if action is None or at_goal else "following"
                    action = None if at_goal else action
                else:
                    t = track(pose, self.path, self._config(s.limits), bumped=now_s < self.recover_until)
                    if t.arrived or at_goal:
                        status = "arrived"
                    else:
                        cmd, status, remaining = t.command, "following", t.remaining_m
        tag = {"index": s.index, "episode": s.episode}
        out: Outputs = {"nav_status": Out({}, m.NavStatusMeta(**tag, goal_id=goal.id if goal else -1, state=status,
                                                              remaining_m=round(remaining, 3), replans=self.replans))}
        if discrete and action is None and status in ("spinning", "recovering"):
            action = "TURN_LEFT"
        if discrete and action is None:
            return out  # nothing to do: no action (the `sync` world waits for one)
        if discrete:
            self.sent_step = s.step
        out["cmd"] = Out({"cmd": np.array([cmd.v, cmd.w, cmd.pitch_rate])},
                         m.CmdMeta(step=s.step, index=s.index, action=action, reason=reason))
        return out
