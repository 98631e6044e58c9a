"""Pairing RGB, depth and odometry by stamp, and refusing old and out-of-order stamps."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from stages.ros2.convert import Bad, Odom
from stages.ros2.drops import Drops
from stages.ros2.sync import FrameSync

RGB = np.zeros((2, 2, 3), np.uint8)
DEPTH = np.zeros((2, 2), np.float32)


def synced(**kw) -> FrameSync:
    s = FrameSync(slop_s=0.01, odom_slop_s=0.05, max_age_s=1.0, **kw)
    for i in range(11):
        s.add_odom(Odom(100.0 + i * 0.1, i * 0.1, 0.0, 0.0))
    return s


def test_an_rgb_and_a_depth_within_slop_make_a_frame_with_the_interpolated_pose() -> None:
    s = synced()
    assert s.add_rgb(100.25, RGB) is None and s.add_depth(100.255, DEPTH) is None
    frame, bads = s.take()
    assert bads == [] and frame.stamp == 100.25 and frame.pose.x == pytest.approx(0.25)
    assert s.take() == (None, [])  # handed over once


def test_only_the_newest_complete_frame_is_taken_and_older_ones_are_superseded() -> None:
    s = synced()
    for t in (100.1, 100.2, 100.3):
        s.add_rgb(t, RGB)
        s.add_depth(t, DEPTH)
    s.add_rgb(100.4, RGB)  # its depth has not come yet
    frame, _ = s.take()
    assert frame.stamp == 100.3 and s.superseded == 2
    s.add_depth(100.4, DEPTH)
    assert s.take()[0].stamp == 100.4


def test_unpaired_stamps_make_no_frame() -> None:
    s = synced()
    s.add_rgb(100.5, RGB)
    s.add_depth(100.53, DEPTH)  # 30 ms apart, slop 10 ms
    assert s.take() == (None, [])


def test_a_frame_ahead_of_the_odometry_waits_for_it_within_the_slop() -> None:
    s = synced()
    s.add_rgb(101.2, RGB)
    s.add_depth(101.2, DEPTH)
    assert s.take()[0] is None  # 0.2 s past the newest odometry: wait
    s.add_odom(Odom(101.1, 1.1, 0.0, 0.0))
    s.add_odom(Odom(101.3, 1.3, 0.0, 0.0))
    assert s.take()[0].pose.x == pytest.approx(1.2)


def test_yaw_is_interpolated_across_pi() -> None:
    s = FrameSync()
    s.add_odom(Odom(1.0, 0.0, 0.0, math.pi - 0.1))
    s.add_odom(Odom(2.0, 0.0, 0.0, -math.pi + 0.1))
    assert abs(s.pose_at(1.5).yaw) == pytest.approx(math.pi)


@pytest.mark.parametrize(("stream", "stamp", "why"), [
    ("rgb", 100.2, "out of order"), ("rgb", 100.3, "out of order"), ("depth", 98.9, "older than the odometry"),
    ("depth", float("nan"), "not a time"), ("rgb", 0.0, "not a time"),
])
def test_old_and_out_of_order_stamps_are_refused_with_a_reason(stream: str, stamp: float, why: str) -> None:
    s = synced()
    assert s.add_rgb(100.3, RGB) is None
    bad = (s.add_rgb if stream == "rgb" else s.add_depth)(stamp, RGB)
    assert bad is not None and bad.kind == "stamp" and why in bad.detail


def test_an_image_older_than_the_last_frame_taken_is_refused() -> None:
    s = synced()
    s.add_rgb(100.5, RGB)
    s.add_depth(100.5, DEPTH)
    assert s.take()[0] is not None
    assert "last frame taken" in s.add_depth(100.45, DEPTH).detail


def test_odometry_out_of_order_and_a_frame_before_all_odometry() -> None:
    s = synced(odom_keep=5)  # keeps 100.6 .. 101.0
    assert s.add_odom(Odom(100.95, 0.0, 0.0, 0.0)).kind == "stamp"
    s.add_rgb(100.3, RGB)
    s.add_depth(100.3, DEPTH)
    frame, bads = s.take()
    assert frame is None and [b.kind for b in bads] == ["odom"]


def test_clear_forgets_what_was_buffered() -> None:
    s = synced()
    s.add_rgb(100.5, RGB)
    s.add_depth(100.5, DEPTH)
    s.clear()
    assert s.take() == (None, []) and s.superseded == 1


def test_drops_log_the_first_few_of_a_kind_then_count(caplog: pytest.LogCaptureFixture) -> None:
    d = Drops(logging.getLogger("rtnav.test.drops"), log_first=2)
    with caplog.at_level(logging.WARNING, "rtnav.test.drops"):
        for _ in range(5):
            d.note("/t", Bad("size", "2x2, expected 4x4"))
        d.note("/t", Bad("encoding", "mono8"))
    assert len(caplog.records) == 3 and "counted, not logged" in caplog.records[1].getMessage()
    assert d.counts == {"size": 5, "encoding": 1} and d.total == 6
