"""Pipeline messages as Foxglove messages: pure functions shared by the recorder and the live view.

A channel's *kind* says which conversion applies; it is found from the meta schema of the port
that writes the channel (`kind_of`): `obs` (RGB and depth as `RawImage`, the camera as
`CameraCalibration`, the pose as `PoseInFrame` and `FrameTransform`s), `frames` (a camera source's
RGB), `state` (the pose), `detections` (`ImageAnnotations`: a box and a label per detection),
`map` (a `Grid`, the occupancy of `nav_msgs/OccupancyGrid`: 100 obstacle, 0 explored, -1 unknown),
`frontiers` (a `SceneUpdate` of spheres), `goal` (`PoseInFrame`), `path` (`PosesInFrame`). Any
other channel is recorded raw only (`stages.record.raw`).

`convert(kind, channel, arrays, meta)` returns `(topic, message)` pairs; the topics are
`/<channel>/<part>` (`/obs/rgb`, `/obs/depth`, `/obs/calibration`, `/obs/pose`, `/obs/tf`, ...).

Frames: the pipeline's world is Habitat's (y up, facing -z at yaw 0); Foxglove's frames are z up,
so the world is shown as `world` in the ROS odometry convention of `stages/ros2/convert.py`
(x = -z_world, y = -x_world, the same yaw). `base` is the robot (x forward), `camera` the camera's
optical frame (z forward, x right, y down) at the camera's height and pitch. Each message's
timestamp is its sim time (a camera source's: its frame's stamp), so detections line up with the
image they were computed from.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from foxglove.messages import (
    CameraCalibration,
    Color,
    FrameTransform,
    Grid,
    ImageAnnotations,
    PackedElementField,
    PackedElementFieldNumericType,
    Point2,
    PointsAnnotation,
    PointsAnnotationType,
    Pose,
    PoseInFrame,
    PosesInFrame,
    Quaternion,
    RawImage,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextAnnotation,
    Timestamp,
    Vector2,
    Vector3,
)

from stages.common.camera import intrinsics

WORLD, BASE, CAMERA = "world", "base", "camera"
# the meta schema of the writer's port -> the conversion (by class name: a subclass is not its base)
KINDS = {"ObsMeta": "obs", "FrameMeta": "frames", "StateMeta": "state", "DetectionsMeta": "detections",
         "MapMeta": "map", "FrontiersMeta": "frontiers", "GoalMeta": "goal", "PathMeta": "path"}
RAW = "raw"
TARGET = Color(r=1.0, g=0.2, b=0.2, a=1.0)  # a detection of the episode's target
OTHER = Color(r=0.2, g=0.9, b=0.3, a=1.0)
WHITE = Color(r=1.0, g=1.0, b=1.0, a=1.0)
SHADE = Color(r=0.0, g=0.0, b=0.0, a=0.6)
FRONTIER = Color(r=0.1, g=0.6, b=1.0, a=0.9)

Converted = list[tuple[str, Any]]


def kind_of(meta_schema: type | None) -> str:
    """The conversion for a channel whose writer's port carries `meta_schema` (`raw`: none)."""
    return KINDS.get(meta_schema.__name__, RAW) if meta_schema is not None else RAW


# ---- geometry ------------------------------------------------------------------------------------
def stamp(seconds: float) -> Timestamp:
    seconds = max(float(seconds), 0.0)
    sec = math.floor(seconds)
    return Timestamp(int(sec), min(round((seconds - sec) * 1e9), 999_999_999))


def world_xy(x: float, z: float) -> tuple[float, float]:
    """A world (x, z) in the `world` frame (z up)."""
    return -float(z), -float(x)


def yaw_quaternion(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def matrix_quaternion(m: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of a 3x3 rotation matrix (Shepperd's method)."""
    t = float(np.trace(m))
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        return (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s
    i = int(np.argmax(np.diag(m)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k]) * 2
    q = [0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (m[j, i] + m[i, j]) / s
    q[k] = (m[k, i] + m[i, k]) / s
    return q[0], q[1], q[2], (m[k, j] - m[j, k]) / s


def camera_rotation(pitch: float) -> np.ndarray:
    """The optical frame's axes (columns x right, y down, z forward) in `base`, pitched up by `pitch`."""
    c, s = math.cos(pitch), math.sin(pitch)
    forward, right = np.array([c, 0.0, s]), np.array([0.0, -1.0, 0.0])
    return np.stack([right, np.cross(forward, right), forward], axis=1)


def _pose(x: float, y: float, yaw: float = 0.0, z: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=yaw_quaternion(yaw))


def field_of(meta: Any, name: str, default: Any = None) -> Any:
    if isinstance(meta, Mapping):
        return meta.get(name, default)
    return getattr(meta, name, default)


def _camera(meta: Any) -> Any:
    cam = field_of(meta, "camera")
    return cam if cam is not None else {}


# ---- conversions ---------------------------------------------------------------------------------
def rgb_image(rgb: np.ndarray, ts: Timestamp, frame_id: str = CAMERA) -> RawImage:
    h, w = rgb.shape[:2]
    return RawImage(timestamp=ts, frame_id=frame_id, width=w, height=h, encoding="rgb8", step=w * 3,
                    data=np.ascontiguousarray(rgb, np.uint8).tobytes())


def depth_image(depth: np.ndarray, ts: Timestamp) -> RawImage:
    h, w = depth.shape
    return RawImage(timestamp=ts, frame_id=CAMERA, width=w, height=h, encoding="32FC1", step=w * 4,
                    data=np.ascontiguousarray(depth, "<f4").tobytes())


def calibration(width: int, height: int, hfov_deg: float, ts: Timestamp) -> CameraCalibration:
    f, cx, cy = intrinsics(width, height, hfov_deg)
    return CameraCalibration(timestamp=ts, frame_id=CAMERA, width=width, height=height, distortion_model="plumb_bob",
                             D=[0.0] * 5, K=[f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
                             R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                             P=[f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0])


def pose_messages(channel: str, pose: np.ndarray, ts: Timestamp, camera_height: float | None = None) -> Converted:
    """The robot's pose (x, z, yaw, pitch) as a `PoseInFrame` and the `world -> base` transform (and,
    given the camera's height, `base -> camera`)."""
    x, y = world_xy(pose[0], pose[1])
    yaw = float(pose[2])
    out: Converted = [(f"/{channel}/pose", PoseInFrame(timestamp=ts, frame_id=WORLD, pose=_pose(x, y, yaw))),
                      (f"/{channel}/tf", FrameTransform(timestamp=ts, parent_frame_id=WORLD, child_frame_id=BASE,
                                                        translation=Vector3(x=x, y=y, z=0.0),
                                                        rotation=yaw_quaternion(yaw)))]
    if camera_height is not None:
        pitch = float(pose[3]) if len(pose) > 3 else 0.0
        out.append((f"/{channel}/camera_tf", FrameTransform(
            timestamp=ts, parent_frame_id=BASE, child_frame_id=CAMERA,
            translation=Vector3(x=0.0, y=0.0, z=float(camera_height)),
            rotation=Quaternion(**dict(zip("xyzw", matrix_quaternion(camera_rotation(pitch)), strict=True))))))
    return out


def obs(channel: str, arrays: Mapping[str, np.ndarray], meta: Any, sim_time: float) -> Converted:
    ts = stamp(sim_time)
    cam = _camera(meta)
    out: Converted = []
    rgb = arrays.get("rgb")
    if rgb is not None:
        out.append((f"/{channel}/rgb", rgb_image(rgb, ts)))
        hfov = field_of(cam, "hfov_deg")
        if hfov:
            out.append((f"/{channel}/calibration", calibration(rgb.shape[1], rgb.shape[0], float(hfov), ts)))
    if arrays.get("depth") is not None:
        out.append((f"/{channel}/depth", depth_image(arrays["depth"], ts)))
    if arrays.get("pose") is not None:
        out += pose_messages(channel, arrays["pose"], ts, field_of(cam, "height"))
    return out


def frames(channel: str, arrays: Mapping[str, np.ndarray], meta: Any, sim_time: float) -> Converted:
    ts = stamp(field_of(meta, "stamp_s", sim_time) or sim_time)
    return [(f"/{channel}/rgb", rgb_image(arrays["rgb"], ts))] if "rgb" in arrays else []


def state(channel: str, arrays: Mapping[str, np.ndarray], meta: Any, sim_time: float) -> Converted:
    return pose_messages(channel, arrays["pose"], stamp(sim_time)) if "pose" in arrays else []


def detections(channel: str, arrays: Mapping[str, np.ndarray], meta: Any, sim_time: float) -> Converted:
    """A box (a closed polyline) and a label with its score per detection; the target's in red."""
    ts = stamp(sim_time)
    n = int(field_of(meta, "n", 0) or 0)
    labels = list(field_of(meta, "labels", []) or [])
    targets = set(field_of(meta, "target_labels", []) or [])
    boxes = arrays.get("boxes", np.zeros((0, 4), np.float32))
    scores = arrays.get("scores", np.zeros((0,), np.float32))
    points, texts = [], []
    for i in range(min(n, len(boxes))):
        x1, y1, x2, y2 = (float(v) for v in boxes[i])
        label = labels[i] if i < len(labels) else "?"
        color = TARGET if label in targets else OTHER
        corners = [Point2(x=x1, y=y1), Point2(x=x2, y=y1), Point2(x=x2, y=y2), Point2(x=x1, y=y2)]
        points.append(PointsAnnotation(timestamp=ts, type=PointsAnnotationType.LineLoop, points=corners,
                                       outline_color=color, thickness=2.0))
        score = f" {float(scores[i]):.2f}" if i < len(scores) else ""
        texts.append(TextAnnotation(timestamp=ts, position=Point2(x=x1, y=max(y1 - 2.0, 0.0)), text=label + score,
                                    font_size=12.0, text_color=WHITE, background_color=SHADE))
    return [(f"/{channel}/boxes", ImageAnnotations(timestamp=ts, points=points, texts=texts))]


def occupancy(obstacles: np.ndarray, explored: np.ndarray) -> np.ndarray:
    """The map as int8 occupancy (100, 0, -1) in the `world` frame's row-major order (rows along y):
    the map's pixel (r, c) covers world (x, z) growing with (c, r), and x_world = -y, z_world = -x."""
    grid = np.full(obstacles.shape, -1, np.int8)
    grid[explored] = 0
    grid[obstacles] = 100
    return np.ascontiguousarray(grid[::-1, ::-1].T)


def grid(channel: str, arrays: Mapping[str, np.ndarray], meta: Any, sim_time: float) -> Converted:
    obstacles = arrays.get("obstacles")
    if obstacles is None:
        return []
    explored = arrays.get("explored", np.zeros_like(obstacles))
    size = obstacles.shape[0]
    ppm = float(field_of(meta, "px_per_m", 1.0))
    ox, oz = (float(v) for v in (field_of(meta, "origin_xz", (0.0, 0.0)) or (0.0, 0.0)))
    edge = (size - size // 2) / ppm
    cell = 1.0 / ppm
    msg = Grid(timestamp=stamp(sim_time), frame_id=WORLD, pose=_pose(-(edge + oz), -(edge + ox)),
               column_count=obstacles.shape[1], cell_size=Vector2(x=cell, y=cell), row_stride=obstacles.shape[1],
               cell_stride=1, fields=[PackedElementField(name="occupancy", offset=0,
                                                         type=PackedElementFieldNumericType.Int8)],
               data=occupancy(obstacles, explored).tobytes())
    return [(f"/{channel}/grid", msg)]


def frontiers(channel: str, arrays: Mapping[str, np.ndarray], meta: Any, sim_time: float) -> Converted:
    pts = arrays.get("waypoints", np.zeros((0, 2)))
    n = min(int(field_of(meta, "n", len(pts)) or 0), len(pts))
    spheres = [SpherePrimitive(pose=_pose(*world_xy(x, z), z=0.1), size=Vector3(x=0.25, y=0.25, z=0.25),
                               color=FRONTIER) for x, z in pts[:n]]
    entity = SceneEntity(timestamp=stamp(sim_time), frame_id=WORLD, id=channel, spheres=spheres)
    return [(f"/{channel}/points", SceneUpdate(entities=[entity]))]


def goal(channel: str, arrays: Mapping[str, np.ndarray], meta: Any, sim_time: float) -> Converted:
    if field_of(meta, "kind") != "point":
        return []
    x, y = world_xy(field_of(meta, "x", 0.0), field_of(meta, "z", 0.0))
    return [(f"/{channel}/pose", PoseInFrame(timestamp=stamp(sim_time), frame_id=WORLD, pose=_pose(x, y)))]


def path(channel: str, arrays: Mapping[str, np.ndarray], meta: Any, sim_time: float) -> Converted:
    pts = arrays.get("points", np.zeros((0, 2)))
    n = min(int(field_of(meta, "n", len(pts)) or 0), len(pts))
    poses = []
    for i in range(n):
        a, b = (pts[i], pts[i + 1]) if i + 1 < n else (pts[i - 1], pts[i]) if n > 1 else (pts[i], pts[i])
        (ax, ay), (bx, by) = world_xy(*a), world_xy(*b)
        x, y = world_xy(*pts[i])
        poses.append(_pose(x, y, math.atan2(by - ay, bx - ax) if (bx - ax or by - ay) else 0.0))
    return [(f"/{channel}/poses", PosesInFrame(timestamp=stamp(sim_time), frame_id=WORLD, poses=poses))]


CONVERTERS = {"obs": obs, "frames": frames, "state": state, "detections": detections, "map": grid,
              "frontiers": frontiers, "goal": goal, "path": path}


def convert(kind: str, channel: str, arrays: Mapping[str, np.ndarray], meta: Any, sim_time: float) -> Converted:
    """The Foxglove messages of one pipeline message (none for a `raw` channel)."""
    fn = CONVERTERS.get(kind)
    return fn(channel, arrays, meta, sim_time) if fn is not None else []
