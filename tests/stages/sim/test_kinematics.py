"""Kinematics and the discrete-action primitives."""

from __future__ import annotations

import math

import pytest

from stages.sim.actions import Action, Primitive
from stages.sim.kinematics import Command, Pose, step
from tests.stages.sim.grids import open_room


def run_primitive(action: Action, pose: Pose, grid) -> tuple[Pose, Primitive, int]:
    prim = Primitive(action, pose)
    moved = 0.0
    n = 0
    while (cmd := prim.command(pose, moved)) is not None:
        pose, _, moved = step(pose, cmd, grid)
        n += 1
    return pose, prim, n


def test_forward_faces_minus_z_and_turns_left_positive() -> None:
    g = open_room()
    p, collided, moved = step(Pose(2.0, 2.0, 0.0), Command(v=0.3), g)
    assert (p.x, collided) == (2.0, False) and p.z == pytest.approx(2.0 - 0.01) and moved == pytest.approx(0.01)
    p, _, _ = step(Pose(2.0, 2.0, math.pi / 2), Command(v=0.3), g)  # yaw +90: faces -x
    assert p.x == pytest.approx(2.0 - 0.01)


def test_collision_blocks_without_sliding() -> None:
    g = open_room()
    p = Pose(2.0, 0.02, math.radians(30))  # close to the z = 0 wall, heading into it at an angle
    p2, collided, moved = step(p, Command(v=3.0), g)
    assert collided and moved < 0.1
    # no sliding: the motion stays on the commanded heading, shortened
    assert math.atan2(-(p2.x - p.x), -(p2.z - p.z)) == pytest.approx(p.yaw, abs=1e-6)


def test_move_forward_is_exactly_025_m_in_one_second() -> None:
    g = open_room()
    pose, prim, n = run_primitive(Action.MOVE_FORWARD, Pose(2.0, 3.0), g)
    assert prim.ended == "done" and pose.z == pytest.approx(3.0 - 0.25, abs=1e-9) and n == 30


def test_turn_is_exactly_30_degrees_in_one_second() -> None:
    g = open_room()
    pose, _prim, n = run_primitive(Action.TURN_LEFT, Pose(2.0, 2.0), g)
    assert pose.yaw == pytest.approx(math.radians(30)) and n == 30
    pose, _prim, n = run_primitive(Action.LOOK_DOWN, Pose(2.0, 2.0), g)
    assert pose.pitch == pytest.approx(-math.radians(30))


def test_blocked_move_ends_on_a_stall() -> None:
    g = open_room()
    _pose, prim, n = run_primitive(Action.MOVE_FORWARD, Pose(2.0, 0.01), g)  # facing the wall
    assert prim.ended == "stall" and n <= 31 + 1
