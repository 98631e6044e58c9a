"""The nav stage on plain messages: spin, stop with a reason, follow the path stage's path, say when
it cannot, report bumps, and the discrete executor's pacing."""

from __future__ import annotations

import numpy as np

from stages.nav.stage import NavStage
from tests.stages.builders import LIMITS, goal, path, state

AHEAD = [(0.0, 0.0), (0.0, -3.0)]  # yaw 0 faces -z
LEFT = [(0.0, 0.0), (-3.0, 0.0)]


def test_spin_stop_and_follow() -> None:
    nav = NavStage.for_test(dims={"P": 64})
    out = nav.step({"state": state(1), "path": None, "goal": goal("spin")})
    assert out["cmd"].arrays["cmd"][1] == LIMITS.w_max and out["nav_status"].meta.state == "spinning"
    out = nav.step({"state": state(2), "path": None, "goal": goal("stop", 2, reason="found")})
    assert out["cmd"].meta.action == "STOP" and out["cmd"].meta.reason == "found"
    out = nav.step({"state": state(3), "path": path(AHEAD, 3), "goal": goal("point", 3, 0.0, -3.0)})
    v, w, _ = out["cmd"].arrays["cmd"]
    assert v > 0.2 and abs(w) < 0.1 and out["nav_status"].meta.state == "following"
    assert out["nav_status"].meta.goal_id == 3 and out["cmd"].meta.step == 3


def test_holds_still_until_a_path_to_this_goal_arrives() -> None:
    nav = NavStage.for_test(dims={"P": 64})
    out = nav.step({"state": state(1), "path": path(AHEAD, 1), "goal": goal("point", 2, -3.0, 0.0)})
    assert out["nav_status"].meta.state == "planning" and not out["cmd"].arrays["cmd"].any()  # the old goal's


def test_unreachable_and_a_blocked_start_from_the_path_stage() -> None:
    nav = NavStage.for_test(dims={"P": 64})
    out = nav.step({"state": state(1), "path": path([], 1, "unreachable"), "goal": goal("point", 1, 0.0, -4.0)})
    assert out["nav_status"].meta.state == "unreachable" and not out["cmd"].arrays["cmd"].any()
    out = nav.step({"state": state(2), "path": path([], 1, "start blocked"), "goal": goal("point", 1, 0.0, -4.0)})
    assert out["nav_status"].meta.state == "recovering" and out["cmd"].arrays["cmd"][1] != 0  # turns to look


def test_a_collision_is_reported_and_the_robot_turns_off_it() -> None:
    nav = NavStage.for_test(dims={"P": 64})
    g = goal("point", 1, 0.0, -3.0)
    nav.step({"state": state(1), "path": path(AHEAD), "goal": g})
    out = nav.step({"state": state(2, collided=True), "path": path([(0.3, 0.0), (0.3, -3.0)]), "goal": g})
    assert out["cmd"].arrays["cmd"][0] == 0.0  # turning towards the path, not pushing on
    meta = out["nav_status"].meta
    assert meta.bump_count == 1 and np.allclose(meta.bumps[0], (0.0, -0.18))  # at the robot's radius (0.18 m)


def test_discrete_mode_sends_one_action_per_finished_one() -> None:
    nav = NavStage.for_test({"executor": "discrete"}, dims={"P": 64})
    g = goal("point", 1, 0.0, -3.0)
    out = nav.step({"state": state(1, cmd_step=-1), "path": path(AHEAD), "goal": g})
    assert out["cmd"].meta.action == "MOVE_FORWARD" and out["nav_status"].meta.state == "following"
    # the sim has not taken it yet, then is carrying it out: nothing new, or it would cut it short
    assert nav.step({"state": state(2, cmd_step=0), "path": path(AHEAD), "goal": g}) is None
    assert nav.step({"state": state(3, cmd_step=1, acting=True), "path": path(AHEAD), "goal": g}) is None
    out = nav.step({"state": state(9, cmd_step=1), "path": path(LEFT, 2), "goal": goal("point", 2, -3.0, 0.0)})
    assert out["cmd"].meta.action == "TURN_LEFT" and out["cmd"].meta.step == 9  # the goal is to the left
    assert nav.step({"state": state(9, cmd_step=1), "path": None, "goal": goal("spin", 3)}) is None  # answered
    out = nav.step({"state": state(10, cmd_step=9), "path": None, "goal": goal("spin", 3)})
    assert out["cmd"].meta.action == "TURN_LEFT" and out["nav_status"].meta.state == "spinning"
    out = nav.step({"state": state(11, cmd_step=10), "path": None, "goal": goal("idle", 4)})
    assert "cmd" not in out and out["nav_status"].meta.state == "idle"  # nothing to do: the sync world waits
    out = nav.step({"state": state(11, cmd_step=10), "path": None, "goal": goal("stop", 5, reason="explored")})
    assert out["cmd"].meta.action == "STOP" and out["cmd"].meta.reason == "explored"


def test_discrete_mode_can_wait_for_a_path_planned_on_the_frame_and_every_bump() -> None:
    nav = NavStage.for_test({"executor": {"name": "discrete", "wait_for_map": True}}, dims={"P": 64})
    g = goal("point", 1, 0.0, -3.0)
    assert nav.step({"state": state(5, cmd_step=-1), "path": path(AHEAD, map_step=4), "goal": g}) is None
    out = nav.step({"state": state(5, cmd_step=-1), "path": path(AHEAD, map_step=5), "goal": g})
    assert out["cmd"].meta.action == "MOVE_FORWARD"
    assert nav.step({"state": state(6, cmd_step=5, collided=True), "path": path(AHEAD, map_step=6),
                     "goal": g}) is None  # the path has not seen the bump yet
    out = nav.step({"state": state(6, cmd_step=5), "path": path(LEFT, map_step=6, bumps=1), "goal": g})
    assert out["cmd"].meta.action == "TURN_LEFT"


def test_the_bump_margin_is_a_param() -> None:
    nav = NavStage.for_test({"bump_margin_m": 0.1}, dims={"P": 64})
    g = goal("point", 1, 0.0, -3.0)
    nav.step({"state": state(1), "path": path(AHEAD), "goal": g})
    out = nav.step({"state": state(2, collided=True), "path": path(AHEAD), "goal": g})
    assert np.allclose(out["nav_status"].meta.bumps[0], (0.0, -0.28))  # 0.28 m ahead: radius + 0.1
