"""The synchronous baselines' navigation on plain messages: the path stage plans on every goal (the
loop's frame) and answers every goal with a path; nav sends exactly one action per loop, a turn
where there is nothing to do, and a blocked MoveForward counts as a bump."""

from __future__ import annotations

import numpy as np

from stages.nav.path_stage import PathStage
from stages.nav.stage import NavStage
from tests.stages.builders import goal, grid, path, state

AHEAD = [(0.0, 0.0), (0.0, -3.0)]  # yaw 0 faces -z


def framed(msg, frame: int):
    msg.frame_id = frame
    return msg


def test_the_path_stage_plans_on_every_goal_and_answers_every_goal() -> None:
    ps = PathStage.for_test({"per_frame": True}, dims={"S": 200, "P": 64})
    free = np.ones((200, 200), bool)
    g = goal("point", 3, 0.0, -3.0)
    out = ps.step({"state": state(7), "map": grid(free, step=7), "goal": framed(g, 7)})
    assert out["path"].meta.map_step == 7 and out["path"].meta.n > 1 and out["path"].meta.replans == 1
    out = ps.step({"state": state(8), "map": grid(free, seq=2, step=8), "goal": framed(goal("point", 3, 0.0, -3.0), 8)})
    assert out["path"].meta.replans == 2 and out["path"].meta.map_step == 8  # the same goal planned again
    out = ps.step({"state": state(9), "map": grid(free, seq=3, step=9), "goal": framed(goal("spin", 4), 9)})
    assert out["path"].meta.goal_id == 4 and out["path"].meta.n == 0  # a spin gets its (empty) path too
    assert ps.mismatches == 0
    ps.step({"state": state(10), "map": grid(free, seq=4, step=9), "goal": framed(goal("spin", 5), 10)})
    assert ps.mismatches == 1  # planned on another frame's map: counted


def per_frame_nav() -> NavStage:
    return NavStage.for_test({"executor": {"name": "discrete", "per_frame": True}}, dims={"P": 64})


def test_one_action_per_loop_and_a_turn_when_there_is_nothing_to_do() -> None:
    nav = per_frame_nav()
    g = goal("point", 1, 0.0, -3.0)
    out = nav.step({"state": state(1), "path": path(AHEAD, map_step=1), "goal": g})
    assert out["cmd"].meta.action == "MOVE_FORWARD" and out["cmd"].meta.step == 1
    # the action done, the same loop's path seen again: no second action for it
    assert nav.step({"state": state(40, cmd_step=1), "path": path(AHEAD, map_step=1), "goal": g}) is None
    out = nav.step({"state": state(41, pose=(0.0, -0.25, 0.0, 0.0), cmd_step=1),
                    "path": path([], status="unreachable", map_step=41), "goal": g})
    assert out["cmd"].meta.action == "TURN_LEFT" and out["nav_status"].meta.state == "unreachable"  # the loop closes
    out = nav.step({"state": state(45, cmd_step=41), "path": path([], gid=2, map_step=45), "goal": goal("idle", 2)})
    assert out["cmd"].meta.action == "TURN_LEFT" and out["nav_status"].meta.state == "idle"
    idle = NavStage.for_test({"executor": {"name": "discrete", "per_frame": True, "hold_action": "IDLE"}},
                             dims={"P": 64})
    out = idle.step({"state": state(1), "path": path([], gid=2, map_step=1), "goal": goal("idle", 2)})
    assert out["cmd"].meta.action == "IDLE"


def test_a_blocked_move_forward_is_a_bump() -> None:
    nav = per_frame_nav()
    g = goal("point", 1, 0.0, -3.0)
    nav.step({"state": state(1), "path": path(AHEAD, map_step=1), "goal": g})
    # in `real` the state nav acts on is long after the collision: collided is False there
    out = nav.step({"state": state(40, pose=(0.0, -0.01, 0.0, 0.0), cmd_step=1),
                    "path": path(AHEAD, map_step=40), "goal": g})
    assert out["nav_status"].meta.bump_count == 1
    out = nav.step({"state": state(80, pose=(0.0, -0.01, 0.0, 0.0), cmd_step=40),
                    "path": path(AHEAD, map_step=80), "goal": g})
    assert out["nav_status"].meta.bump_count == 1  # the escape's turn: not a MoveForward, not a bump
