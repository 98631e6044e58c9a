"""ROS 2 messages to and from the pipeline's arrays and metas: no node, no DDS, never raises on input.

A conversion of what a robot sent returns the value or a `Bad` (its kind, for counting, and one line
saying what was wrong), so one broken frame costs a log line and a count, never the stage.

Frames. The pipeline's world follows Habitat (y up, the robot faces -z at yaw 0, yaw positive to the
left, `stages/common/robot.py`); ROS's odometry frame is REP 103 (x forward, y left, z up). The
mapping is the rotation world (x, z, yaw) = (-y_ros, -x_ros, yaw_ros), so a robot starting at the
odometry origin faces -z, and a yaw rate is the same number in both.
"""

from __future__ import annotations

import array
import math
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from sensor_msgs.msg import CameraInfo, Image

from stages.common.camera import intrinsics

RGB_ENCODINGS = ("rgb8", "bgr8")
DEPTH_ENCODINGS = ("16UC1", "32FC1")  # millimetres, metres; 0 (or non-finite) is no return
BadKind = Literal["encoding", "size", "camera_info", "decode", "stamp", "odom", "command"]


@dataclass(frozen=True)
class Bad:
    """Why an input was refused: `kind` is what is counted, `detail` the log line."""

    kind: BadKind
    detail: str


# ---- stamps and frames ---------------------------------------------------------------------------
def stamp_s(stamp: Any) -> float:
    """A `builtin_interfaces/Time` in seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def to_stamp(t: float) -> Time:
    sec = math.floor(t)
    return Time(sec=int(sec), nanosec=min(round((t - sec) * 1e9), 999_999_999))


def ros_to_world(x: float, y: float, yaw: float) -> tuple[float, float, float]:
    """An odometry-frame (x, y, yaw) as the pipeline's world (x, z, yaw)."""
    return -y, -x, yaw


def world_to_ros(x: float, z: float, yaw: float = 0.0) -> tuple[float, float, float]:
    """The pipeline's world (x, z, yaw) as an odometry-frame (x, y, yaw)."""
    return -z, -x, yaw


def yaw_of(q: Any) -> float:
    """The rotation about z of a quaternion (x, y, z, w), radians."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _set_yaw(q: Any, yaw: float) -> None:
    q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)


# ---- from the robot -------------------------------------------------------------------------------
def _check_image(msg: Any, encodings: tuple[str, ...], width: int, height: int, bpp: int) -> Bad | None:
    if msg.encoding not in encodings:
        return Bad("encoding", f"encoding {msg.encoding!r}, expected one of {', '.join(encodings)}")
    if (msg.width, msg.height) != (width, height):
        return Bad("size", f"{msg.width}x{msg.height}, expected {width}x{height}")
    if msg.step < width * bpp or len(msg.data) < msg.step * height:
        return Bad("size", f"step {msg.step} and {len(msg.data)} bytes do not hold {width}x{height} {msg.encoding}")
    return None


def _rows(msg: Any, bpp: int) -> np.ndarray:
    """The image's bytes as (height, width * bpp), the row padding cut off (a view, no copy)."""
    buf = np.frombuffer(msg.data, np.uint8, count=msg.step * msg.height)
    return buf.reshape(msg.height, msg.step)[:, : msg.width * bpp]


def rgb_from_image(msg: Image, width: int, height: int) -> np.ndarray | Bad:
    """A `sensor_msgs/Image` (rgb8 or bgr8) as uint8 (height, width, 3) RGB."""
    bad = _check_image(msg, RGB_ENCODINGS, width, height, 3)
    if bad is not None:
        return bad
    rgb = _rows(msg, 3).reshape(height, width, 3)
    return rgb[..., ::-1] if msg.encoding == "bgr8" else rgb


def rgb_from_compressed(msg: Any, width: int, height: int) -> np.ndarray | Bad:
    """A `sensor_msgs/CompressedImage` (JPEG or PNG colour) as uint8 (height, width, 3) RGB."""
    fmt = msg.format.lower()
    if "compresseddepth" in fmt or not any(k in fmt for k in ("jpeg", "jpg", "png")):
        return Bad("encoding", f"compressed format {msg.format!r}, expected a JPEG or PNG colour image")
    bgr = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        return Bad("decode", f"{len(msg.data)} bytes of {msg.format!r} do not decode")
    if bgr.shape[:2] != (height, width):
        return Bad("size", f"{bgr.shape[1]}x{bgr.shape[0]}, expected {width}x{height}")
    return bgr[..., ::-1]


def depth_from_image(msg: Image, width: int, height: int) -> np.ndarray | Bad:
    """A depth `sensor_msgs/Image` (16UC1 mm or 32FC1 m) as float32 (height, width) metres, no return 0."""
    bpp = 2 if msg.encoding == "16UC1" else 4
    bad = _check_image(msg, DEPTH_ENCODINGS, width, height, bpp)
    if bad is not None:
        return bad
    dtype = np.dtype(np.uint16 if bpp == 2 else np.float32).newbyteorder(">" if msg.is_bigendian else "<")
    raw = _rows(msg, bpp).view(dtype).reshape(height, width)
    if bpp == 2:
        return raw.astype(np.float32) * np.float32(0.001)
    depth = raw.astype(np.float32)
    depth[~np.isfinite(depth)] = 0.0
    return depth


@dataclass(frozen=True)
class CameraModel:
    """What the pipeline takes of a `CameraInfo`: its size and horizontal field of view (the pipeline's
    camera has square pixels and a centred principal point; `caveat` says how far this one is off)."""

    width: int
    height: int
    hfov_deg: float
    caveat: str = ""


def camera_from_info(msg: CameraInfo, width: int, height: int, tolerance: float = 0.05) -> CameraModel | Bad:
    """The camera of a `CameraInfo` whose size is the image's; fx from K (or P when K is empty)."""
    if (msg.width, msg.height) != (width, height):
        return Bad("size", f"camera_info is {msg.width}x{msg.height}, the images {width}x{height}")
    k = [float(v) for v in msg.k]
    if k[0] <= 0:
        k = [float(msg.p[i]) for i in (0, 1, 2, 4, 5, 6, 8, 9, 10)]
    fx, fy, cx, cy = k[0], k[4], k[2], k[5]
    if not all(math.isfinite(v) for v in (fx, fy, cx, cy)) or fx <= 0 or fy <= 0:
        return Bad("camera_info", f"camera_info has no usable focal length (fx {fx:g}, fy {fy:g})")
    hfov = math.degrees(2 * math.atan(width / (2 * fx)))
    off = []
    if abs(fx - fy) > tolerance * fx:
        off.append(f"fx {fx:.1f} != fy {fy:.1f}")
    if abs(cx - width / 2) > tolerance * width or abs(cy - height / 2) > tolerance * height:
        off.append(f"principal point ({cx:.1f}, {cy:.1f}) is off the centre")
    return CameraModel(width, height, hfov, "; ".join(off))


@dataclass(frozen=True)
class Odom:
    stamp: float  # s
    x: float  # the pipeline's world (x, z, yaw)
    z: float
    yaw: float


def pose_from_odometry(msg: Odometry) -> Odom | Bad:
    """A `nav_msgs/Odometry`'s pose in the pipeline's world."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    vals = (p.x, p.y, q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in vals) or q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w < 1e-6:
        return Bad("odom", f"odometry pose is not finite or its quaternion is zero: {vals}")
    x, z, yaw = ros_to_world(p.x, p.y, yaw_of(q))
    return Odom(stamp_s(msg.header.stamp), x, z, yaw)


def velocity_from_twist(msg: Twist) -> tuple[float, float] | Bad:
    """(v, w) of a `geometry_msgs/Twist` (forward m/s, left-positive rad/s)."""
    v, w = float(msg.linear.x), float(msg.angular.z)
    if not (math.isfinite(v) and math.isfinite(w)):
        return Bad("command", f"non-finite twist ({v}, {w})")
    return v, w


# ---- to the robot ---------------------------------------------------------------------------------
def twist(v: float, w: float) -> Twist:
    msg = Twist()
    msg.linear.x, msg.angular.z = float(v), float(w)
    return msg


def pose_stamped(x: float, z: float, yaw: float, stamp: float, frame_id: str) -> PoseStamped:
    """A world (x, z, yaw) as a `PoseStamped` in the odometry frame."""
    msg = PoseStamped()
    msg.header.stamp, msg.header.frame_id = to_stamp(stamp), frame_id
    rx, ry, ryaw = world_to_ros(x, z, yaw)
    msg.pose.position.x, msg.pose.position.y = rx, ry
    _set_yaw(msg.pose.orientation, ryaw)
    return msg


def path_msg(points: np.ndarray, stamp: float, frame_id: str) -> Path:
    """World (x, z) points as a `nav_msgs/Path`, each pose facing the next point."""
    msg = Path()
    msg.header.stamp, msg.header.frame_id = to_stamp(stamp), frame_id
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    for i, (x, z) in enumerate(pts):
        if len(pts) < 2:
            dx = dz = 0.0
        else:
            a, b = (pts[i], pts[i + 1]) if i + 1 < len(pts) else (pts[i - 1], pts[i])
            dx, dz = b - a
        msg.poses.append(pose_stamped(float(x), float(z), math.atan2(-dx, -dz) if (dx or dz) else 0.0, stamp,
                                      frame_id))
    return msg


def occupancy_grid(obstacles: np.ndarray, explored: np.ndarray, origin_xz: tuple[float, float], px_per_m: float,
                   stamp: float, frame_id: str) -> OccupancyGrid:
    """The obstacle map as a `nav_msgs/OccupancyGrid`: 100 an obstacle, 0 explored free, -1 unknown.

    The map's pixel (r, c) covers world x from (c - c0) / ppm + origin_x (and z likewise from r), with
    c0 = size // 2 (`stages/mapping/obstacle_map.py`); in the odometry frame x_ros = -z and
    y_ros = -x, so the grid's rows (y_ros) and columns (x_ros) are the map reversed and transposed.
    """
    size = obstacles.shape[0]
    grid = np.full(obstacles.shape, -1, np.int8)
    grid[explored] = 0
    grid[obstacles] = 100
    ros = np.ascontiguousarray(grid[::-1, ::-1].T)
    msg = OccupancyGrid()
    msg.header.stamp, msg.header.frame_id = to_stamp(stamp), frame_id
    info = msg.info
    info.map_load_time = msg.header.stamp
    info.resolution = float(1.0 / px_per_m)
    info.width, info.height = size, size
    edge = (size - size // 2) / px_per_m
    info.origin.position.x = -(edge + origin_xz[1])
    info.origin.position.y = -(edge + origin_xz[0])
    info.origin.orientation.w = 1.0
    data = array.array("b")
    data.frombytes(ros.tobytes())
    msg.data = data
    return msg


# ---- the simulator as a robot ---------------------------------------------------------------------
def image_of_rgb(rgb: np.ndarray, stamp: float, frame_id: str) -> Image:
    msg = Image()
    msg.header.stamp, msg.header.frame_id = to_stamp(stamp), frame_id
    msg.height, msg.width = rgb.shape[:2]
    msg.encoding, msg.is_bigendian, msg.step = "rgb8", 0, rgb.shape[1] * 3
    msg.data = np.ascontiguousarray(rgb, np.uint8).tobytes()
    return msg


def image_of_depth(depth: np.ndarray, stamp: float, frame_id: str, encoding: str = "16UC1") -> Image:
    """Depth in metres as 16UC1 millimetres (the RealSense's) or 32FC1 metres."""
    msg = Image()
    msg.header.stamp, msg.header.frame_id = to_stamp(stamp), frame_id
    msg.height, msg.width = depth.shape
    if encoding == "16UC1":
        raw = np.clip(np.rint(np.asarray(depth, np.float64) * 1000.0), 0, 65535).astype("<u2")
    else:
        raw = np.asarray(depth, "<f4")
    msg.encoding, msg.is_bigendian, msg.step = encoding, 0, depth.shape[1] * raw.itemsize
    msg.data = np.ascontiguousarray(raw).tobytes()
    return msg


def camera_info_of(width: int, height: int, hfov_deg: float, stamp: float, frame_id: str) -> CameraInfo:
    """The `CameraInfo` of the pipeline's pinhole camera (square pixels, centred, no distortion)."""
    f, cx, cy = intrinsics(width, height, hfov_deg)
    msg = CameraInfo()
    msg.header.stamp, msg.header.frame_id = to_stamp(stamp), frame_id
    msg.width, msg.height, msg.distortion_model = width, height, "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


def odometry_of(x: float, z: float, yaw: float, stamp: float, frame_id: str, child_frame_id: str) -> Odometry:
    """A world pose as `nav_msgs/Odometry` in the odometry frame (pose only; the twist is left zero)."""
    msg = Odometry()
    msg.header.stamp, msg.header.frame_id, msg.child_frame_id = to_stamp(stamp), frame_id, child_frame_id
    rx, ry, ryaw = world_to_ros(x, z, yaw)
    msg.pose.pose.position.x, msg.pose.pose.position.y = rx, ry
    _set_yaw(msg.pose.pose.orientation, ryaw)
    return msg
