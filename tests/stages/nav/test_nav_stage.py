"""The nav stage on plain messages: spin, stop with a reason, follow a point, say when it cannot."""

from __future__ import annotations

import numpy as np

from pipeline.stage import received
from stages.common import messages as m
from stages.nav.stage import NavStage

S = 200
LIMITS = m.LimitsMeta(v_max=0.25, w_max=0.52, radius=0.18)


def state(step: int, pose=(0.0, 0.0, 0.0, 0.0), collided: bool = False, cmd_step: int | None = None,
          acting: bool = False):
    meta = m.StateMeta(index=0, episode="e", step=step, scene="s", category="couch", sim_time=step / 30, done=False,
                       cmd_step=step - 1 if cmd_step is None else cmd_step, collided=collided, acting=acting,
                       limits=LIMITS)
    return received({"pose": np.array(pose, np.float64)}, meta, seq=step)


def grid(free: np.ndarray, seq: int = 1, step: int = -1):
    return received({"navigable": free}, m.MapMeta(index=0, episode="e", origin_xz=(0.0, 0.0), px_per_m=20.0,
                                                   step=step), seq=seq)


def goal(kind: str, gid: int = 1, x: float = 0.0, z: float = 0.0, reason: str = ""):
    return received({}, m.GoalMeta(index=0, episode="e", id=gid, kind=kind, x=x, z=z, reason=reason))


def test_spin_stop_and_follow() -> None:
    nav = NavStage.for_test(dims={"S": S})
    free = np.ones((S, S), bool)
    out = nav.step({"state": state(1), "map": grid(free), "goal": goal("spin")})
    assert out["cmd"].arrays["cmd"][1] == LIMITS.w_max and out["nav_status"].meta.state == "spinning"
    out = nav.step({"state": state(2), "map": grid(free), "goal": goal("stop", 2, reason="found")})
    assert out["cmd"].meta.action == "STOP" and out["cmd"].meta.reason == "found"
    out = nav.step({"state": state(3), "map": grid(free), "goal": goal("point", 3, 0.0, -3.0)})
    v, w, _ = out["cmd"].arrays["cmd"]
    assert v > 0.2 and abs(w) < 0.1 and out["nav_status"].meta.state == "following"
    assert out["nav_status"].meta.goal_id == 3 and out["cmd"].meta.step == 3


def test_an_unreachable_goal_and_a_blocked_start_are_told_apart() -> None:
    nav = NavStage.for_test(dims={"S": S})
    walled = np.ones((S, S), bool)
    walled[60:64, :] = False  # a wall across the map at z = -2
    out = nav.step({"state": state(1), "map": grid(walled), "goal": goal("point", 1, 0.0, -4.0)})
    assert out["nav_status"].meta.state == "unreachable" and not out["cmd"].arrays["cmd"].any()
    boxed = np.zeros((S, S), bool)
    out = nav.step({"state": state(2), "map": grid(boxed, 2), "goal": goal("point", 2, 0.0, -4.0)})
    assert out["nav_status"].meta.state == "recovering" and out["cmd"].arrays["cmd"][1] != 0  # turns to look


def test_a_collision_is_remembered_and_planned_around() -> None:
    nav = NavStage.for_test(dims={"S": S})
    free = np.ones((S, S), bool)
    nav.step({"state": state(1), "map": grid(free), "goal": goal("point", 1, 0.0, -3.0)})
    out = nav.step({"state": state(2, collided=True), "map": grid(free), "goal": goal("point", 1, 0.0, -3.0)})
    assert nav.bumps and out["cmd"].arrays["cmd"][0] == 0.0  # turning away, not pushing on
    near_bump = [p for p in nav.path if -0.5 < p[1] < -0.1]  # the bump: 0.28 m ahead, blocked 0.18 m round
    assert near_bump and all(abs(p[0]) > 0.18 for p in near_bump), nav.path
    replans = nav.replans
    nav.step({"state": state(3, collided=True), "map": grid(free), "goal": goal("point", 1, 0.0, -3.0)})
    assert len(nav.bumps) == 2 and nav.replans == replans  # scraping on: remembered, replanned at most at 2 Hz


def test_discrete_mode_sends_one_action_per_finished_one() -> None:
    nav = NavStage.for_test({"mode": "discrete"}, dims={"S": S})
    free = np.ones((S, S), bool)
    out = nav.step({"state": state(1, cmd_step=-1), "map": grid(free), "goal": goal("point", 1, 0.0, -3.0)})
    assert out["cmd"].meta.action == "MOVE_FORWARD" and out["nav_status"].meta.state == "following"
    # the sim has not taken it yet, then is carrying it out: nothing new, or it would cut it short
    assert nav.step({"state": state(2, cmd_step=0), "map": grid(free), "goal": goal("point", 1, 0.0, -3.0)}) is None
    assert nav.step({"state": state(3, cmd_step=1, acting=True), "map": grid(free),
                     "goal": goal("point", 1, 0.0, -3.0)}) is None
    out = nav.step({"state": state(9, cmd_step=1), "map": grid(free), "goal": goal("point", 1, -3.0, 0.0)})
    assert out["cmd"].meta.action == "TURN_LEFT" and out["cmd"].meta.step == 9  # the goal moved to the left
    assert nav.step({"state": state(9, cmd_step=1), "map": grid(free), "goal": goal("spin", 2)}) is None  # answered
    out = nav.step({"state": state(10, cmd_step=9), "map": grid(free), "goal": goal("spin", 2)})
    assert out["cmd"].meta.action == "TURN_LEFT" and out["nav_status"].meta.state == "spinning"
    out = nav.step({"state": state(11, cmd_step=10), "map": grid(free), "goal": goal("idle", 3)})
    assert "cmd" not in out and out["nav_status"].meta.state == "idle"  # nothing to do: the sync world waits
    out = nav.step({"state": state(11, cmd_step=10), "map": grid(free), "goal": goal("stop", 4, reason="explored")})
    assert out["cmd"].meta.action == "STOP" and out["cmd"].meta.reason == "explored"


def test_discrete_mode_can_wait_for_the_map_of_the_frame() -> None:
    nav = NavStage.for_test({"mode": "discrete", "wait_for_map": True}, dims={"S": S})
    free = np.ones((S, S), bool)
    g = goal("point", 1, 0.0, -3.0)
    assert nav.step({"state": state(5, cmd_step=-1), "map": grid(free, step=4), "goal": g}) is None  # an older map
    out = nav.step({"state": state(5, cmd_step=-1), "map": grid(free, 2, step=5), "goal": g})
    assert out["cmd"].meta.action == "MOVE_FORWARD"


def test_discrete_mode_replans_on_every_collision() -> None:
    nav = NavStage.for_test({"mode": "discrete"}, dims={"S": S})
    free = np.ones((S, S), bool)
    g = goal("point", 1, 0.0, -3.0)
    nav.step({"state": state(1, cmd_step=-1), "map": grid(free), "goal": g})
    nav.step({"state": state(2, cmd_step=1, collided=True), "map": grid(free), "goal": g})
    replans = nav.replans
    out = nav.step({"state": state(3, cmd_step=2, collided=True), "map": grid(free), "goal": g})
    assert nav.replans == replans + 1 and out["cmd"].meta.action in ("TURN_LEFT", "TURN_RIGHT")  # not into it again
