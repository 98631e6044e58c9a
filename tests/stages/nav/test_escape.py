"""Getting unstuck, closed loop with the sim's own kinematics: a path that leans into a wall the map
got wrong pins the follower (no sliding); the escape probes headings and gets the robot off it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from stages.common.navgrid import NavGrid
from stages.common.robot import Command, Pose
from stages.nav.escape import Escape, EscapeConfig
from stages.nav.stage import NavStage
from stages.sim.kinematics import step
from tests.stages.builders import goal, path, state

# a wall left of x = 2 for z < 2.5 (the sim's grid, already eroded by the radius)
SIM_FREE = np.ones((100, 100), bool)
SIM_FREE[:50, :40] = False
SIM = NavGrid(SIM_FREE, origin=(0.0, 0.0), resolution=0.05)
# as the path stage kept planning it in val_mini episode 2-9: its first stretch leans into the wall
# (the map had the wall's end short of the sim's), the robot on the wall's edge
PATH = [(2.0, 2.0), (1.8, 2.6), (1.8, 3.5)]


def drive(nav: NavStage, seconds: float) -> tuple[Pose, int, list[str]]:
    pose, collided, hits, statuses = Pose(2.0, 2.0, math.atan2(0.2, -0.6)), False, 0, []
    g = goal("point", 1, *PATH[-1])
    for k in range(1, int(seconds * 30)):
        st = dataclasses.replace(state(k, (pose.x, pose.z, pose.yaw, 0.0), collided), write_ns=int(k / 30 * 1e9))
        out = nav.step({"state": st, "path": path(PATH), "goal": g})
        statuses.append(out["nav_status"].meta.state)
        v, w, _ = out["cmd"].arrays["cmd"]
        pose, collided, _ = step(pose, Command(float(v), float(w)), SIM)
        hits += collided
    return pose, hits, statuses


def test_the_follower_alone_stays_pinned_on_the_wall_the_escape_gets_it_off() -> None:
    assert SIM.navigable(2.0, 2.0) and not SIM.navigable(1.99, 2.0)
    never = {"executor": {"name": "velocity", "escape": {"stuck_after": 10**9}}}  # the follower as it was
    pinned = NavStage.for_test(never, dims={"P": 64})
    pose, hits, _ = drive(pinned, 40.0)
    assert math.hypot(pose.x - 2.0, pose.z - 2.0) < 0.02 and hits > 1000, (pose, hits)

    nav = NavStage.for_test(dims={"P": 64})
    pose, hits, statuses = drive(nav, 40.0)
    assert "escaping" in statuses and nav.executor.escape.escapes == 1 and statuses[-1] == "arrived"
    assert math.hypot(pose.x - PATH[-1][0], pose.z - PATH[-1][1]) < 0.15 and hits < 20, (pose, hits)


def test_an_escape_tries_the_next_heading_when_one_is_blocked_and_then_lets_go() -> None:
    esc = Escape(EscapeConfig(stuck_after=2, offsets_deg=(90.0, -90.0)))
    p = Pose(0.0, 0.0, 0.0)
    assert esc.update(p, False, 0.25, 0.5) is None
    assert esc.update(p, True, 0.25, 0.5) is None  # one pinned state is not stuck yet
    cmd = esc.update(p, True, 0.25, 0.5)
    assert esc.active and cmd == Command(0.0, 0.5)  # stuck: turn left to +90 deg
    left = Pose(0.0, 0.0, math.radians(90))
    assert esc.update(left, False, 0.25, 0.5) == Command(0.125, 0.0)  # aligned: drive
    assert esc.update(left, True, 0.25, 0.5) == Command(0.0, -0.5)  # blocked there too: turn to -90
    right = Pose(0.0, 0.0, math.radians(-90))
    assert esc.update(right, False, 0.25, 0.5) == Command(0.125, 0.0)
    assert esc.update(Pose(0.1, 0.0, right.yaw), False, 0.25, 0.5) == Command(0.125, 0.0)
    assert esc.update(Pose(0.16, 0.0, right.yaw), False, 0.25, 0.5) is None and not esc.active  # free
    for _ in range(2):
        esc.update(Pose(0.16, 0.0, 0.0), True, 0.25, 0.5)
    esc.update(Pose(0.16, 0.0, math.radians(90)), False, 0.25, 0.5)
    esc.update(Pose(0.16, 0.0, math.radians(90)), True, 0.25, 0.5)
    esc.update(Pose(0.16, 0.0, math.radians(-90)), False, 0.25, 0.5)
    assert esc.update(Pose(0.16, 0.0, math.radians(-90)), True, 0.25, 0.5) is None  # every heading blocked
    assert not esc.active


def test_collisions_with_turns_between_them_are_stuck_too_and_moving_away_is_not() -> None:
    """val 2-0 at 5ac576c: the follower turned in place between bumps (face the path, creep, bump),
    so no two collided states came in a row and the robot sat 36 s at one pose with no escape."""
    esc = Escape(EscapeConfig(stuck_after=3))
    p = Pose(0.0, 0.0, 0.0)
    assert esc.update(p, False, 0.25, 0.5) is None  # arrived at the wall
    for k in range(2):
        assert esc.update(p, True, 0.25, 0.5) is None  # a creep into the wall, refused
        turned = Pose(0.0, 0.0, 0.1 * (-1) ** k)
        assert esc.update(turned, False, 0.25, 0.5) is None  # facing the path again: no collision
        p = Pose(0.0, 0.0, 0.0)
    assert esc.update(p, True, 0.25, 0.5) is not None and esc.active  # the third bump at the same place
    away = Escape(EscapeConfig(stuck_after=3))
    for x in (0.0, 0.03, 0.06, 0.09):  # bumps along a wall, 3 cm apart: it gets somewhere
        assert away.update(Pose(x, 0.0, 0.0), True, 0.25, 0.5) is None
        away.update(Pose(x + 0.03, 0.0, 0.0), False, 0.25, 0.5)
    assert not away.active
