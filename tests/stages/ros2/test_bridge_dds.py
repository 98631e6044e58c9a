"""The robot bridge over real DDS: a "robot" (an rclpy node in another process) publishes RGB-D,
CameraInfo and odometry, good and bad, and records what the bridge sends back. Each test body runs
in its own network namespace with only loopback (tests/stages/ros2/netns.py)."""

from __future__ import annotations

import math

import pytest

from tests.stages.ros2.netns import run_isolated


@pytest.fixture(scope="module")
def run() -> dict:
    return run_isolated("tests.stages.ros2.scenarios", "robot")


def test_good_frames_reach_obs_paired_with_their_pose(run: dict) -> None:
    assert run["rc"] == 0
    first = [o for o in run["obs"] if o["index"] == 0]
    good = {2, 3, 4, 7, 8, 9, 10, 11}
    assert len(first) >= 6, first  # a frame superseded before a step took it is fine, not most of them
    for o in first:
        k = o["r"] - 10
        assert k in good and o["g"] == 200 and o["category"] == "chair"
        assert o["depth"] == pytest.approx(1.0 + 0.01 * k, abs=6e-4)  # 16UC1 mm and 32FC1 m alike
        x, z, yaw, pitch = o["pose"]  # 0.1 m ahead per frame: world -z
        assert (x, z, yaw) == pytest.approx((0.0, -0.1 * k, 0.0), abs=1e-6)
        assert pitch == pytest.approx(math.radians(-20)) and o["height"] == 1.2
        assert o["hfov"] == pytest.approx(79.0)
    stamps = [o["stamp"] for o in run["obs"]]
    assert stamps == sorted(stamps)


def test_every_kind_of_bad_input_is_dropped_and_counted(run: dict) -> None:
    r = run["results"]
    assert r["ros2_dropped_camera_info"] == 4  # 2 RGB and 2 depth before any CameraInfo
    assert r["ros2_dropped_encoding"] == 1  # mono8
    assert r["ros2_dropped_size"] == 2  # a half-size RGB, a CameraInfo of another size
    assert r["ros2_dropped_stamp"] == 1  # a depth image older than the previous one
    assert r["ros2_dropped_odom"] == 1  # a zero quaternion
    assert r["ros2_dropped"] == 9 and r["ros2_received_rgb"] == 16
    # every good odometry of a search went out as a state or is counted as replaced before one did;
    # in the robot's pauses the fixed rate sent the newest pose again (until odom_timeout_s, 0.5 s)
    fresh = r["ros2_states"] - r["ros2_state_repeats"]
    assert fresh + r["ros2_odom_unsent"] == r["ros2_received_odom"] - r["ros2_dropped_odom"]
    assert r["ros2_state_repeats"] >= 10 and r["ros2_cap_waits"] >= 0


def test_commands_go_out_as_twist_clamped_with_the_watchdog_and_stop(run: dict) -> None:
    cmds = [(v, w) for _, v, w in run["robot"]["cmd_vel"]]
    assert (0.25, -0.5) in cmds  # 0.5 m/s, -0.9 rad/s clamped to the limits
    assert 0.1 not in [v for v, _ in cmds]  # the stale command (an older step) was not sent
    moving = cmds.index((0.25, -0.5))
    assert cmds[moving + 1] == (0.0, 0.0)  # the watchdog: no command for 0.3 s
    assert cmds[-1] == (0.0, 0.0) and run["robot"]["stop"] == ["found"]
    r = run["results"]
    assert r["ros2_watchdog_stops"] == 1 and r["ros2_stale_cmds"] == 1 and r["ros2_stops"] == 1
    assert run["finished"] == "STOP: found"


def test_a_new_target_starts_a_new_search(run: dict) -> None:
    cats = {(i, c) for i, _, c, _ in run["states"]}
    assert cats == {(0, "chair"), (1, "bed")}
    assert run["states"][-1][3] is True  # done after the STOP
    assert any(o["index"] == 1 and o["category"] == "bed" and o["r"] - 10 >= 12 for o in run["obs"])
    steps = [s for _, s, _, _ in run["states"]]
    assert steps == sorted(set(steps))


def test_the_map_goal_and_path_reach_the_robot_in_the_odometry_frame(run: dict) -> None:
    rob = run["robot"]
    (grid,) = rob["map"]
    assert grid["size"] == [40, 40] and grid["frame"] == "odom" and grid["resolution"] == pytest.approx(0.1)
    # the obstacle at pixel (r, c) = (5, 7): world x = (7 - 20 + 0.5) / 10, z = (5 - 20 + 0.5) / 10
    x, z = (7 - 20 + 0.5) / 10, (5 - 20 + 0.5) / 10
    (cell,) = grid["occupied"]
    i, j = divmod(cell, 40)
    ox, oy = grid["origin"]
    assert (ox + (j + 0.5) * 0.1, oy + (i + 0.5) * 0.1) == pytest.approx((-z, -x))
    assert rob["goal"] == [[2.0, 1.0]]
    assert rob["path"] == [[[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]]]
