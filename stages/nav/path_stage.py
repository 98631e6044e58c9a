"""The path stage: fast marching from the robot to the planner's goal, off the 30 Hz control loop.

Marching is the slow part of navigation (a few ms on a 3 m crop, hundreds on a wide one on a slow
CPU) and scikit-fmm holds the GIL, so it runs in its own process at its own rate: the nav stage
follows the newest path on every state and never waits for a plan. On each tick it plans when
needed: a new goal, a goal moved further than `goal_moved_m`, new bumps (the collisions nav reports
on `nav_status`, at most every `bump_replan_s`; every one in `discrete` mode, where a bump is a whole
action), a start standing in an obstacle, or a grown map (at most every `replan_s`). It publishes
the path whenever it replans or sees a newer map, with that map's step, so that a synchronous
executor can wait for a path that has seen its frame.

`per_frame` (the synchronous baselines, triggered by `goal`): each goal message is the loop's
decision on one frame; the stage plans on every one of them, on the map of that frame (a map of
another step is counted in `path_frame_mismatches`), and publishes a path for every goal, an empty
one for a goal that needs none (spin, stop, idle), so that navigation acts once per loop. The path
carries the goal's frame id and the map's step.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from pipeline.stage import Inputs, Out, Outputs, Received, Stage, StageContext, StageParams
from stages.common import messages as m
from stages.nav.pathing import MapFrame, plan_path

Point = tuple[float, float]
BUMPS_USED = 50  # the newest bumps planned around (nav reports as many)


class PathParams(StageParams):
    replan_s: float = Field(default=1.0, gt=0)  # replan at most this often as the map grows
    clearance_m: float = Field(default=0.1, ge=0)  # room kept beyond the map's own dilation by the radius
    goal_moved_m: float = Field(default=0.25, gt=0)  # a goal moved further than this is a new plan
    bump_replan_s: float = Field(default=0.5, ge=0)  # collisions replan at most this often
    every_bump: bool = False  # replan on each new bump (discrete actions: one bump is one action)
    per_frame: bool = False  # plan on every goal message, publish for every goal (trigger: goal)


def without_bumps(navigable: np.ndarray, frame: MapFrame, bumps: list[Point], radius: float) -> np.ndarray:
    """The navigable map with a disc of the robot's radius blocked round each bump point."""
    if not bumps:
        return navigable
    free = navigable.copy()
    k = math.ceil(radius * frame.px_per_m)  # the obstacle point dilated by the robot's radius
    for b in bumps:
        r, c = frame.px(b)
        rr, cc = np.ogrid[max(0, r - k):r + k + 1, max(0, c - k):c + k + 1]
        disc = (rr - r) ** 2 + (cc - c) ** 2 <= k * k
        free[max(0, r - k):r + k + 1, max(0, c - k):c + k + 1][disc] = False
    return free


class PathStage(Stage):
    Params = PathParams
    reads = {"state": m.STATE, "map": m.MAP.only("navigable"), "goal": m.GOAL, "nav_status": m.NAV_STATUS.optional()}
    writes = {"path": m.PATH}

    def setup(self, ctx: StageContext) -> None:
        self.p: PathParams = ctx.params
        self.capacity = int(ctx.dims.get("P", 256))
        self.mismatches = 0  # per_frame: goals planned on a map of another frame, this episode
        self.episode: int | None = None
        self._reset(None)

    def _reset(self, index: int | None) -> None:
        if self.p.per_frame and self.episode is not None:
            self.ctx.write_record("episodes", self.episode, {"path_frame_mismatches": self.mismatches})
        self.mismatches = 0
        self.episode = index
        self.path: list[Point] | None = None
        self.status = "ok"
        self.plan_for: tuple[int, float, float] | None = None  # (goal id, x, z) the path was planned to
        self.planned_at = -math.inf
        self.planned_map_seq = -1
        self.bumps_planned = 0  # nav's bump count the path accounts for
        self.bump_planned_at = -math.inf
        self.forget_before = 0  # bumps before this count are ignored (they walled the robot in)
        self.replans = 0
        self.published: tuple[int, int, int] | None = None  # (goal id, replans, map step) last published

    def _needs_plan(self, goal: m.GoalMeta, grid_seq: int, bump_count: int, now_s: float) -> bool:
        if self.plan_for is None or self.plan_for[0] != goal.id or self.status == "start blocked":
            return True
        if math.hypot(goal.x - self.plan_for[1], goal.z - self.plan_for[2]) > self.p.goal_moved_m:
            return True
        bump_due = self.p.every_bump or now_s - self.bump_planned_at >= self.p.bump_replan_s
        if bump_count > self.bumps_planned and bump_due:
            return True
        return grid_seq != self.planned_map_seq and now_s - self.planned_at >= self.p.replan_s

    def step(self, inputs: Inputs) -> Outputs | None:
        state, goal_msg, grid, nav = inputs["state"], inputs["goal"], inputs["map"], inputs.get("nav_status")
        if state is None or state.meta.done or grid is None or goal_msg is None:
            return None
        s: m.StateMeta = state.meta
        if s.index != self.episode:
            self._reset(s.index)
        goal: m.GoalMeta = goal_msg.meta
        if self.p.per_frame:
            return self._per_frame(goal_msg, grid, state, nav)
        if goal.index != s.index or grid.meta.index != s.index or goal.kind != "point":
            return None
        x, z = (float(v) for v in state.arrays["pose"][:2])
        bump_count, bumps = self._bumps(nav, s.index)
        now_s = state.write_ns / 1e9
        if self._needs_plan(goal, grid.seq, bump_count, now_s):
            self._plan(goal, grid, (x, z), bumps[-BUMPS_USED:], bump_count, s.limits.radius, now_s)
        news = (goal.id, self.replans, grid.meta.step)
        if news == self.published:
            return None  # the same path, seen on the same map: nothing new for nav
        self.published = news
        return self._path_out(s, goal, grid)

    def _bumps(self, nav: Received | None, index: int) -> tuple[int, list[Point]]:
        """Nav's bump count and the bumps to plan around (those before forget_before left out)."""
        if nav is None or nav.meta.index != index:
            return 0, []
        count = nav.meta.bump_count
        first = count - len(nav.meta.bumps)  # the count of the oldest bump listed
        return count, [tuple(b) for i, b in enumerate(nav.meta.bumps) if first + i >= self.forget_before]

    def _per_frame(self, goal_msg: Received, grid: Received, state: Received, nav: Received | None) -> Outputs | None:
        """The loop's plan: on every goal, on the map of the goal's frame; a path for every goal."""
        s: m.StateMeta = state.meta
        goal: m.GoalMeta = goal_msg.meta
        if goal.index != s.index or grid.meta.index != s.index:
            return None  # another episode's goal or map: not this loop's
        if grid.meta.step != goal_msg.frame_id:
            self.mismatches += 1
        if goal.kind == "point":
            bump_count, bumps = self._bumps(nav, s.index)
            x, z = (float(v) for v in state.arrays["pose"][:2])
            self._plan(goal, grid, (x, z), bumps[-BUMPS_USED:], bump_count, s.limits.radius, state.write_ns / 1e9)
        else:
            self.path, self.status = [], "ok"  # nothing to follow: spin, stop or wait
        return self._path_out(s, goal, grid)

    def _path_out(self, s: m.StateMeta, goal: m.GoalMeta, grid: Received) -> Outputs:
        pts = np.zeros((self.capacity, 2), np.float64)
        n = 0
        if self.path:
            n = min(len(self.path), self.capacity)  # a longer path is cut: it is replanned long before its end
            pts[:n] = self.path[:n]
        meta = m.PathMeta(index=s.index, episode=s.episode, goal_id=goal.id, status=self.status, n=n,
                          bumps=self.bumps_planned, map_step=grid.meta.step, replans=self.replans)
        return {"path": Out({"points": pts}, meta)}

    def _plan(self, goal: m.GoalMeta, grid: Received, start: Point, bumps: list[Point], bump_count: int,
              radius: float, now_s: float) -> None:
        navigable = np.asarray(grid.arrays["navigable"])
        frame = MapFrame(navigable.shape[0], grid.meta.px_per_m, grid.meta.origin_xz)
        target = (goal.x, goal.z)
        self.path, why = plan_path(without_bumps(navigable, frame, bumps, radius), frame, start, target,
                                   clearance_m=self.p.clearance_m)
        if self.path is None and bumps:  # the remembered bumps may wall the robot in: forget them
            self.forget_before = bump_count
            self.path, why = plan_path(navigable, frame, start, target, clearance_m=self.p.clearance_m)
        self.status = "ok" if self.path is not None else why
        if bump_count > self.bumps_planned:
            self.bump_planned_at = now_s
        self.plan_for, self.planned_at, self.planned_map_seq = (goal.id, goal.x, goal.z), now_s, grid.seq
        self.bumps_planned = bump_count
        self.replans += 1

    def teardown(self) -> None:
        self._reset(None)  # per_frame: the last episode's record
