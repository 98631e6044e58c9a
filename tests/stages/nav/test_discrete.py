"""The discrete-action executor: the next action along a path, and a closed loop of ideal actions."""

from __future__ import annotations

import math

from stages.common.robot import Pose
from stages.nav.discrete import DiscreteConfig, next_action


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
