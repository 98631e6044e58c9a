"""The path stage on plain messages: plans to the goal, tells unreachable from a blocked start,
plans round reported bumps (at most at 2 Hz, or on every one), says which map step it has seen."""

from __future__ import annotations

import numpy as np

from pipeline.stage import received
from stages.common import messages as m
from stages.nav.path_stage import PathStage
from tests.stages.builders import goal, grid, state

S = 200  # the map's side, pixels (10 m at 20 px/m)


def nav_status(bumps: list[tuple[float, float]], count: int | None = None):
    return received({}, m.NavStatusMeta(index=0, episode="e", goal_id=1, state="following",
                                        bump_count=len(bumps) if count is None else count, bumps=bumps))


def points(out) -> np.ndarray:
    return out["path"].arrays["points"][:out["path"].meta.n]


def test_plans_to_the_goal_and_publishes_the_map_step_it_saw() -> None:
    ps = PathStage.for_test(dims={"S": S, "P": 64})
    free = np.ones((S, S), bool)
    out = ps.step({"state": state(1), "map": grid(free, step=7), "goal": goal("point", 3, 0.0, -3.0)})
    meta = out["path"].meta
    assert meta.status == "ok" and meta.goal_id == 3 and meta.map_step == 7 and meta.replans == 1
    pts = points(out)
    assert np.allclose(pts[0], (0.0, 0.0)) and np.hypot(*(pts[-1] - (0.0, -3.0))) < 0.1
    out = ps.step({"state": state(2), "map": grid(free, step=8), "goal": goal("point", 3, 0.0, -3.0)})
    assert out["path"].meta.replans == 1 and out["path"].meta.map_step == 8  # same goal, within replan_s
    assert ps.step({"state": state(3), "map": grid(free), "goal": goal("spin", 4)}) is None


def test_an_unreachable_goal_and_a_blocked_start_are_told_apart() -> None:
    ps = PathStage.for_test(dims={"S": S, "P": 64})
    walled = np.ones((S, S), bool)
    walled[60:64, :] = False  # a wall across the map at z = -2
    out = ps.step({"state": state(1), "map": grid(walled), "goal": goal("point", 1, 0.0, -4.0)})
    assert out["path"].meta.status == "unreachable" and out["path"].meta.n == 0
    boxed = np.zeros((S, S), bool)
    out = ps.step({"state": state(2), "map": grid(boxed, 2), "goal": goal("point", 2, 0.0, -4.0)})
    assert out["path"].meta.status == "start blocked"


def test_reported_bumps_are_planned_around_at_most_twice_a_second() -> None:
    ps = PathStage.for_test(dims={"S": S, "P": 64})
    free = np.ones((S, S), bool)
    g = goal("point", 1, 0.0, -3.0)
    ps.step({"state": state(1), "map": grid(free), "goal": g})
    bump = [(0.0, -0.28)]  # 0.28 m ahead of the start, blocked 0.18 m round
    out = ps.step({"state": state(2), "map": grid(free), "goal": g, "nav_status": nav_status(bump)})
    assert out["path"].meta.bumps == 1 and out["path"].meta.replans == 2
    near_bump = [p for p in points(out) if -0.5 < p[1] < -0.1]
    assert near_bump and all(abs(p[0]) > 0.18 for p in near_bump), points(out)
    out = ps.step({"state": state(3), "map": grid(free), "goal": g, "nav_status": nav_status(bump * 2)})
    assert out is None and ps.replans == 2 and ps.bumps_planned == 1  # the same instant: not again


def test_every_bump_replans_for_discrete_actions_and_walls_are_forgotten() -> None:
    ps = PathStage.for_test({"every_bump": True}, dims={"S": S, "P": 64})
    free = np.ones((S, S), bool)
    g = goal("point", 1, 0.0, -3.0)
    ps.step({"state": state(1), "map": grid(free), "goal": g})
    ps.step({"state": state(2), "map": grid(free), "goal": g, "nav_status": nav_status([(0.0, -0.28)])})
    ring = [(0.3 * np.cos(a), 0.3 * np.sin(a)) for a in np.linspace(0, 2 * np.pi, 24, endpoint=False)]
    out = ps.step({"state": state(3), "map": grid(free), "goal": g, "nav_status": nav_status(ring, count=25)})
    # walled in by its own bumps: planned without them rather than giving up
    assert out["path"].meta.replans == 3 and out["path"].meta.status == "ok" and out["path"].meta.bumps == 25


def test_nothing_is_published_when_neither_the_plan_nor_the_map_is_new() -> None:
    ps = PathStage.for_test(dims={"S": S, "P": 64})
    free = np.ones((S, S), bool)
    g = goal("point", 1, 0.0, -3.0)
    assert ps.step({"state": state(1), "map": grid(free, step=3), "goal": g}) is not None
    assert ps.step({"state": state(2), "map": grid(free, step=3), "goal": g}) is None
    assert ps.step({"state": state(3), "map": grid(free, step=4), "goal": g})["path"].meta.map_step == 4
