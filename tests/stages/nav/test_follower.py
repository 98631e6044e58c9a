"""The path follower drives the robot's own kinematics along paths, within the limits."""

from __future__ import annotations

import math

import numpy as np

from stages.common.navgrid import NavGrid
from stages.common.robot import DT, Pose, RobotLimits
from stages.nav.follower import FollowerConfig, track
from stages.sim.kinematics import step

LIMITS = RobotLimits()  # 0.25 m/s, 30 deg/s
OPEN = NavGrid(np.ones((200, 200), bool), origin=(-5.0, -5.0), resolution=0.05)


def drive(pose: Pose, path: list[tuple[float, float]], seconds: float = 60) -> tuple[Pose, int, float, float]:
    """(final pose, steps, largest |w|, largest distance from the path's corners' polyline)."""
    cfg = FollowerConfig()
    w_max, worst = 0.0, 0.0
    for k in range(int(seconds / DT)):
        t = track(pose, path, LIMITS.v_max, LIMITS.w_max, cfg)
        if t.arrived:
            return pose, k, w_max, worst
        assert 0 <= t.command.v <= LIMITS.v_max + 1e-9 and abs(t.command.w) <= LIMITS.w_max + 1e-9
        w_max = max(w_max, abs(t.command.w))
        worst = max(worst, abs(t.cross_track_m))
        pose, _, _ = step(pose, t.command, OPEN, DT)
    raise AssertionError(f"not arrived after {seconds} s: {pose}")


def test_a_corner_path_is_driven_to_its_end_near_the_optimal_time() -> None:
    path = [(0.0, 0.0), (0.0, -2.0), (2.0, -2.0)]
    end, steps, w_max, worst = drive(Pose(0.0, 0.0, 0.0), path)
    assert w_max > 0.3  # it did turn the corner
    assert math.hypot(end.x - 2.0, end.z + 2.0) <= 0.1
    optimal = 4.0 / 0.25 + math.radians(90) / math.radians(30)  # drive 4 m, turn 90 deg
    assert steps * DT <= 1.3 * optimal, steps * DT
    assert worst < 0.35  # the corner is cut by less than the lookahead


def test_a_goal_behind_turns_in_place_first() -> None:
    t = track(Pose(0.0, 0.0, 0.0), [(0.0, 0.0), (0.0, 3.0)], LIMITS.v_max, LIMITS.w_max)  # facing -z, path +z
    assert t.command.v == 0.0 and abs(t.command.w) == LIMITS.w_max
    t = track(Pose(0.0, 0.0, 0.0), [(0.0, 0.0), (0.5, -3.0)], LIMITS.v_max, LIMITS.w_max)  # 9.5 deg off: drive, steer
    assert t.command.v > 0.2 and t.command.w < 0  # the path is to the right: turn right


def test_after_a_bump_it_faces_the_path_just_ahead_then_creeps() -> None:
    # facing -x (yaw 90 deg), the path goes -z then -x: the lookahead point is ahead-left, but the
    # next centimetres of the path are to the right: face them first
    path = [(0.0, 0.0), (0.0, -0.5), (-2.0, -0.5)]
    t = track(Pose(0.0, 0.0, math.radians(90)), path, LIMITS.v_max, LIMITS.w_max)
    assert t.command.v > 0 or t.command.w != 0
    t = track(Pose(0.0, 0.0, math.radians(90)), path, LIMITS.v_max, LIMITS.w_max, bumped=True)
    assert t.command.v == 0.0 and t.command.w < 0
    t = track(Pose(0.0, 0.0, math.radians(0)), path, LIMITS.v_max, LIMITS.w_max, bumped=True)  # facing along: creep
    assert 0 < t.command.v < LIMITS.v_max
