"""The bridge's message conversion on hand-made ROS messages: no node, no DDS."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from stages.common.robot import forward
from stages.ros2 import convert as cv

W, H = 8, 6


def image(encoding: str, data: np.ndarray, step: int | None = None, big: bool = False, w: int = W,
          h: int = H) -> Image:
    msg = Image(encoding=encoding, width=w, height=h, is_bigendian=int(big))
    raw = data.tobytes()
    msg.step = step if step is not None else len(raw) // h
    msg.data = raw
    return msg


def test_rgb8_and_bgr8_give_the_same_rgb() -> None:
    rgb = np.random.default_rng(0).integers(0, 255, (H, W, 3), np.uint8)
    assert np.array_equal(cv.rgb_from_image(image("rgb8", rgb), W, H), rgb)
    assert np.array_equal(cv.rgb_from_image(image("bgr8", rgb[..., ::-1].copy()), W, H), rgb)


def test_row_padding_is_cut_off() -> None:
    rgb = np.arange(H * W * 3, dtype=np.uint8).reshape(H, W, 3)
    padded = np.zeros((H, W * 3 + 4), np.uint8)
    padded[:, : W * 3] = rgb.reshape(H, -1)
    assert np.array_equal(cv.rgb_from_image(image("rgb8", padded, step=W * 3 + 4), W, H), rgb)


@pytest.mark.parametrize(("msg", "kind"), [
    (image("mono8", np.zeros((H, W), np.uint8)), "encoding"),
    (image("rgba8", np.zeros((H, W, 4), np.uint8)), "encoding"),
    (image("rgb8", np.zeros((H, W + 2, 3), np.uint8), w=W + 2), "size"),
    (image("rgb8", np.zeros((H - 1, W, 3), np.uint8), h=H - 1), "size"),
    (image("rgb8", np.zeros((H, W, 3), np.uint8), step=W * 3 - 1), "size"),  # a step shorter than a row
    (image("rgb8", np.zeros((H - 1, W, 3), np.uint8), step=W * 3), "size"),  # fewer bytes than step * height
])
def test_a_bad_rgb_image_is_a_reason_not_an_exception(msg: Image, kind: str) -> None:
    bad = cv.rgb_from_image(msg, W, H)
    assert isinstance(bad, cv.Bad) and bad.kind == kind and bad.detail


def test_depth_16uc1_is_millimetres_and_32fc1_metres_with_no_return_as_zero() -> None:
    mm = np.full((H, W), 1234, np.uint16)
    mm[0, 0] = 0
    d = cv.depth_from_image(image("16UC1", mm), W, H)
    assert d.dtype == np.float32 and d[0, 0] == 0 and d[1, 1] == pytest.approx(1.234)
    m = np.full((H, W), 2.5, np.float32)
    m[0, :3] = (np.nan, np.inf, -np.inf)
    d = cv.depth_from_image(image("32FC1", m), W, H)
    assert (d[0, :3] == 0).all() and d[2, 2] == 2.5
    assert cv.depth_from_image(image("16UC1", mm.astype(">u2"), big=True), W, H)[1, 1] == pytest.approx(1.234)


@pytest.mark.parametrize(("msg", "kind"), [
    (image("8UC1", np.zeros((H, W), np.uint8)), "encoding"),
    (image("rgb8", np.zeros((H, W, 3), np.uint8)), "encoding"),
    (image("16UC1", np.zeros((H, W * 2), np.uint16), w=W * 2), "size"),
])
def test_a_bad_depth_image_is_a_reason(msg: Image, kind: str) -> None:
    bad = cv.depth_from_image(msg, W, H)
    assert isinstance(bad, cv.Bad) and bad.kind == kind


def test_compressed_colour_decodes_and_refuses_what_is_not_a_colour_image() -> None:
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:, :, 0] = 200
    ok, png = cv2.imencode(".png", rgb[..., ::-1])
    assert ok
    msg = CompressedImage(format="rgb8; png compressed bgr8")
    msg.data = png.tobytes()
    assert np.array_equal(cv.rgb_from_compressed(msg, W, H), rgb)
    assert cv.rgb_from_compressed(msg, W * 2, H).kind == "size"
    depth = CompressedImage(format="16UC1; compressedDepth png")
    depth.data = png.tobytes()
    assert cv.rgb_from_compressed(depth, W, H).kind == "encoding"
    junk = CompressedImage(format="jpeg")
    junk.data = b"not a jpeg"
    assert cv.rgb_from_compressed(junk, W, H).kind == "decode"


def info(w: int = 640, h: int = 480, fx: float = 386.0, fy: float | None = None, cx: float | None = None) -> CameraInfo:
    msg = CameraInfo(width=w, height=h)
    msg.k = [fx, 0.0, w / 2 if cx is None else cx, 0.0, fx if fy is None else fy, h / 2, 0.0, 0.0, 1.0]
    return msg


def test_camera_info_gives_the_horizontal_field_of_view() -> None:
    cam = cv.camera_from_info(info(), 640, 480)
    assert cam.hfov_deg == pytest.approx(math.degrees(2 * math.atan(320 / 386.0))) and cam.caveat == ""
    assert "fx" in cv.camera_from_info(info(fy=300.0), 640, 480).caveat
    assert "principal point" in cv.camera_from_info(info(cx=400.0), 640, 480).caveat
    back = cv.camera_from_info(cv.camera_info_of(320, 240, 79.0, 1.0, "cam"), 320, 240)
    assert back.hfov_deg == pytest.approx(79.0)


def test_camera_info_from_p_when_k_is_empty_and_bad_ones_refused() -> None:
    msg = CameraInfo(width=640, height=480)
    msg.p = [386.0, 0.0, 320.0, 0.0, 0.0, 386.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    assert cv.camera_from_info(msg, 640, 480).hfov_deg == pytest.approx(cv.camera_from_info(info(), 640, 480).hfov_deg)
    assert cv.camera_from_info(CameraInfo(width=640, height=480), 640, 480).kind == "camera_info"
    assert cv.camera_from_info(info(w=1280, h=720), 640, 480).kind == "size"


def odom(x: float, y: float, yaw: float, t: float = 5.0) -> Odometry:
    msg = Odometry()
    msg.header.stamp = cv.to_stamp(t)
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    q = msg.pose.pose.orientation
    q.z, q.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return msg


def test_odometry_maps_forward_and_left_onto_the_pipelines_world() -> None:
    o = cv.pose_from_odometry(odom(0.0, 0.0, 0.0, t=12.25))
    assert (o.x, o.z, o.yaw, o.stamp) == (0.0, 0.0, 0.0, pytest.approx(12.25))
    ahead = cv.pose_from_odometry(odom(1.0, 0.0, 0.0))  # 1 m along the robot's heading at yaw 0
    assert (ahead.x, ahead.z) == pytest.approx(forward(0.0))
    left = cv.pose_from_odometry(odom(0.0, 1.0, math.pi / 2))  # 1 m to its left, turned left
    assert (left.x, left.z) == pytest.approx(forward(math.pi / 2)) and left.yaw == pytest.approx(math.pi / 2)
    back = cv.odometry_of(left.x, left.z, left.yaw, 5.0, "odom", "base_link")
    assert cv.pose_from_odometry(back) == left


def test_bad_odometry_is_a_reason() -> None:
    msg = odom(float("nan"), 0.0, 0.0)
    assert cv.pose_from_odometry(msg).kind == "odom"
    zero = odom(0.0, 0.0, 0.0)
    zero.pose.pose.orientation.w = 0.0
    assert cv.pose_from_odometry(zero).kind == "odom"
    t = Twist()
    t.linear.x = float("inf")
    assert cv.velocity_from_twist(t).kind == "command"
    assert cv.velocity_from_twist(cv.twist(0.2, -0.3)) == (0.2, -0.3)


def test_stamps_round_trip_to_the_microsecond() -> None:
    for t in (0.0, 1.5, 1_765_000_000.123456):
        assert cv.stamp_s(cv.to_stamp(t)) == pytest.approx(t, abs=1e-6)


def test_the_occupancy_grid_puts_each_cell_where_the_world_has_it() -> None:
    size, ppm, origin = 40, 10.0, (1.0, -2.0)
    obstacles = np.zeros((size, size), bool)
    explored = np.zeros((size, size), bool)
    explored[10:30, 10:30] = True
    # an obstacle at world (x, z) = (1.55, -2.35): pixel (r, c) as stages/mapping/obstacle_map.py has it
    x, z = 1.55, -2.35
    r, c = int(np.floor((z - origin[1]) * ppm)) + size // 2, int(np.floor((x - origin[0]) * ppm)) + size // 2
    obstacles[r, c] = True
    g = cv.occupancy_grid(obstacles, explored, origin, ppm, 3.0, "odom")
    assert (g.info.width, g.info.height, g.header.frame_id) == (size, size, "odom")
    assert g.info.resolution == pytest.approx(0.1)
    data = np.frombuffer(g.data, np.int8).reshape(size, size)
    assert (data == 100).sum() == 1 and (data == 0).sum() == 20 * 20 - 1 and (data == -1).sum() == size * size - 400
    rx, ry, _ = cv.world_to_ros(x, z)
    i, j = int((ry - g.info.origin.position.y) / g.info.resolution), int((rx - g.info.origin.position.x) /
                                                                          g.info.resolution)
    assert data[i, j] == 100


def test_path_and_goal_in_the_odometry_frame() -> None:
    p = cv.path_msg(np.array([[0.0, 0.0], [0.0, -1.0], [-1.0, -1.0]]), 2.0, "odom")
    xs = [(q.pose.position.x, q.pose.position.y) for q in p.poses]
    assert xs == [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)]  # ahead, then to the left
    yaws = [cv.yaw_of(q.pose.orientation) for q in p.poses]
    assert yaws == pytest.approx([0.0, math.pi / 2, math.pi / 2])
    g = cv.pose_stamped(-1.0, -1.0, 0.0, 2.0, "odom")
    assert (g.pose.position.x, g.pose.position.y, g.header.frame_id) == (1.0, 1.0, "odom")
    assert cv.path_msg(np.zeros((0, 2)), 2.0, "odom").poses == []


def test_the_sims_frames_round_trip() -> None:
    rgb = np.random.default_rng(1).integers(0, 255, (H, W, 3), np.uint8)
    assert np.array_equal(cv.rgb_from_image(cv.image_of_rgb(rgb, 1.0, "c"), W, H), rgb)
    depth = np.random.default_rng(2).uniform(0.5, 5.0, (H, W)).astype(np.float32)
    assert np.abs(cv.depth_from_image(cv.image_of_depth(depth, 1.0, "c"), W, H) - depth).max() <= 0.0005
    assert np.array_equal(cv.depth_from_image(cv.image_of_depth(depth, 1.0, "c", "32FC1"), W, H), depth)
