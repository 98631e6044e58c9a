"""The nav stage: follows the path stage's path to the planner's goal, by its executor.

Each `state` (30 Hz in `real`) goes to the executor chosen by `executor` (`executor.py` has the
interface): `velocity` (the default: `velocity.py`, the path follower's (v, w) on every state) or
`discrete` (`discrete.py`: MoveForward / TurnLeft / TurnRight, one per finished action, as the
synchronous baselines drive). A `point` goal is followed along the newest path the path stage
(`path_stage.py`, its own process and rate) planned to it; `spin` turns in place; `stop` sends the
STOP action with the planner's reason; `idle` holds still. Nothing here waits for fast marching:
until a path to a new goal arrives the robot holds still (`planning`). A collision is remembered
where it happened and reported on `nav_status`, which the path stage plans around and the planner
reads to choose its next goal.

In `sync`, run `discrete` on a timer (`rate_hz`), not triggered by the state, so that a new goal is
taken up without a new state; or, as the synchronous baselines do, `discrete` with `per_frame`,
triggered by `path`: one action per loop (`discrete.py`).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from pipeline.choice import Choice
from pipeline.stage import Inputs, Out, Outputs, Stage, StageContext, StageParams
from stages.common import messages as m
from stages.common.robot import Pose
from stages.nav.discrete import DiscreteConfig, DiscreteExecutor
from stages.nav.executor import Executor, Situation
from stages.nav.path_stage import BUMPS_USED
from stages.nav.velocity import VelocityConfig, VelocityExecutor

ExecutorConfig = Choice(VelocityConfig, DiscreteConfig)


class NavParams(StageParams):
    executor: ExecutorConfig = VelocityConfig()
    # a collision marks an obstacle this far beyond the robot's radius, straight ahead (the sim says
    # only that the step was blocked, not where); the path stage blocks a disc of the radius round it.
    # 0.1 until this default changed: in a door 0.5 m wide for the robot's centre, a mark 0.28 m
    # ahead blocked the door itself (30 `val` episodes: SR 0.70 against 0.77, docs/agent.md "Figures")
    bump_margin_m: float = Field(default=0.0, ge=0)


def executor_for(cfg: VelocityConfig | DiscreteConfig) -> Executor:
    match cfg:
        case VelocityConfig():
            return VelocityExecutor(cfg)
        case DiscreteConfig():
            return DiscreteExecutor(cfg)


class NavStage(Stage):
    Params = NavParams
    reads = {"state": m.STATE, "path": m.PATH, "goal": m.GOAL}
    writes = {"cmd": m.CMD, "nav_status": m.NAV_STATUS}

    def setup(self, ctx: StageContext) -> None:
        self.p: NavParams = ctx.params
        self.executor = executor_for(self.p.executor)
        self.bumps: list[tuple[float, float]] = []  # where the robot ran into what the map did not show
        self.episode: int | None = None

    def step(self, inputs: Inputs) -> Outputs | None:
        state, goal_msg, path_msg = inputs["state"], inputs["goal"], inputs["path"]
        if state is None or state.meta.done:
            return None
        s: m.StateMeta = state.meta
        if s.index != self.episode:
            self.episode, self.bumps = s.index, []
            self.executor.reset()
        if not self.executor.answers(s):
            return None
        x, z, yaw, pitch = (float(v) for v in state.arrays["pose"])
        ex = self.executor
        blocked = isinstance(ex, DiscreteExecutor) and ex.cfg.per_frame and ex.take_bump(Pose(x, z, yaw, pitch))
        if s.collided or blocked:  # the map missed an obstacle: remember it just ahead, for the path stage
            ahead = s.limits.radius + self.p.bump_margin_m
            self.bumps.append((round(x - math.sin(yaw) * ahead, 3), round(z - math.cos(yaw) * ahead, 3)))
        goal: m.GoalMeta | None = goal_msg.meta if goal_msg is not None and goal_msg.meta.index == s.index else None
        path: m.PathMeta | None = None
        points: list[tuple[float, float]] = []
        if path_msg is not None and goal is not None and path_msg.meta.index == s.index \
                and path_msg.meta.goal_id == goal.id:
            path = path_msg.meta
            points = [(float(a), float(b)) for a, b in path_msg.arrays["points"][:path.n]]
        d = self.executor.decide(Situation(s, Pose(x, z, yaw, pitch), state.write_ns / 1e9, goal, path, points,
                                           len(self.bumps)))
        if d is None:
            return None
        tag = {"index": s.index, "episode": s.episode}
        out: Outputs = {"nav_status": Out({}, m.NavStatusMeta(
            **tag, goal_id=goal.id if goal else -1, state=d.status, remaining_m=round(d.remaining_m, 3),
            replans=path.replans if path else 0, bump_count=len(self.bumps), bumps=self.bumps[-BUMPS_USED:]))}
        if d.send:
            c = d.command
            out["cmd"] = Out({"cmd": np.array([c.v, c.w, c.pitch_rate])},
                             m.CmdMeta(step=s.step, index=s.index, action=d.action, reason=d.reason))
        return out
