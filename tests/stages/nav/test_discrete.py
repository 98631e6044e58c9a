"""The discrete-action executor: the next action along a path, a closed loop of ideal actions, and
its escape from a blocked heading."""

from __future__ import annotations

import math

from stages.common.robot import Pose
from stages.nav.discrete import DiscreteConfig, DiscreteEscape, next_action


def test_forward_along_the_path_turn_towards_it_and_none_at_its_end() -> None:
    facing = Pose(0.0, 0.0, 0.0, 0.0)  # yaw 0 faces -z; the left is -x
    assert next_action(facing, [(0.0, 0.0), (0.0, -2.0)])[0] == "MOVE_FORWARD"
    assert next_action(facing, [(0.0, 0.0), (-2.0, 0.0)])[0] == "TURN_LEFT"
    assert next_action(facing, [(0.0, 0.0), (2.0, 0.0)])[0] == "TURN_RIGHT"
    assert next_action(facing, [(0.0, 0.0), (0.0, 2.0)])[0] in ("TURN_LEFT", "TURN_RIGHT")  # behind
    assert next_action(facing, [(0.0, 0.0), (0.0, -0.1)]) == (None, 0.0)
    # within half a turn (15 deg) of the heading: step, do not dither
    a, left = next_action(facing, [(0.0, 0.0), (-0.1, -0.5), (-0.1, -2.0)])
    assert a == "MOVE_FORWARD" and left > 1.9


def test_ideal_actions_follow_an_l_shaped_path_to_its_end() -> None:
    cfg = DiscreteConfig()
    path = [(0.0, 0.0), (0.0, -2.0), (-2.0, -2.0)]
    pose, actions = Pose(0.0, 0.0, math.radians(90), 0.0), []
    for _ in range(60):
        a, _ = next_action(pose, path, cfg)
        if a is None:
            break
        actions.append(a)
        if a == "MOVE_FORWARD":
            pose = Pose(pose.x - cfg.forward_m * math.sin(pose.yaw), pose.z - cfg.forward_m * math.cos(pose.yaw),
                        pose.yaw, 0.0)
        else:
            turn = math.radians(cfg.turn_deg) * (1 if a == "TURN_LEFT" else -1)
            pose = Pose(pose.x, pose.z, pose.yaw + turn, 0.0)
    assert a is None and math.hypot(pose.x + 2.0, pose.z + 2.0) <= cfg.arrive_m
    assert actions.count("MOVE_FORWARD") <= 4 * 4 + 2  # 4 m of path in 0.25 m steps, a step or two spare
    assert actions.count("TURN_LEFT") + actions.count("TURN_RIGHT") <= 6  # 90 deg right, then 90 left


def test_a_blocked_step_probes_headings_off_it_until_one_gets_through() -> None:
    """A wall along -z blocks every step whose heading is within 45 deg of it (as a path hugging an
    obstacle at a glancing angle does); the path keeps asking for MoveForward."""
    turn = math.radians(30)
    esc, pose = DiscreteEscape(), Pose(0.0, 0.0, 0.0, 0.0)
    sent = []
    for _ in range(20):
        a = esc.update(pose, "MOVE_FORWARD")
        sent.append(a)
        if a == "MOVE_FORWARD" and abs(pose.yaw) > math.radians(45):
            pose = Pose(pose.x - 0.25 * math.sin(pose.yaw), pose.z - 0.25 * math.cos(pose.yaw), pose.yaw, 0.0)
        elif a in ("TURN_LEFT", "TURN_RIGHT"):
            pose = Pose(pose.x, pose.z, pose.yaw + (turn if a == "TURN_LEFT" else -turn), 0.0)
        if pose.x != 0.0:
            break
    # blocked, one turn left: blocked, back and one right: blocked, back and two left: through
    assert sent == ["MOVE_FORWARD", "TURN_LEFT", "MOVE_FORWARD", "TURN_RIGHT", "TURN_RIGHT", "MOVE_FORWARD",
                    "TURN_LEFT", "TURN_LEFT", "TURN_LEFT", "MOVE_FORWARD"], sent
    assert esc.escapes == 1 and esc.attempt == 2
    assert esc.update(pose, "TURN_RIGHT") == "TURN_RIGHT" and esc.attempt is None  # the path's again
    assert esc.update(pose, "MOVE_FORWARD") == "MOVE_FORWARD"  # a turn is never taken for a blocked step
