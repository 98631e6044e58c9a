"""The Foxglove conversions and the raw codec, on plain messages."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shm import ArraySpec
from stages.common import messages as m
from stages.record import convert as c
from stages.record import raw
from tests.stages.builders import CAMERA, LIMITS, goal, path, state


def _obs_meta() -> dict:
    return m.ObsMeta(index=0, episode="e", step=3, scene="s", category="couch", sim_time=0.1, done=False, cmd_step=2,
                     collided=False, limits=LIMITS, camera=CAMERA).model_dump(mode="json")


def test_each_message_schema_has_its_conversion() -> None:
    assert c.kind_of(m.ObsMeta) == "obs" and c.kind_of(m.StateMeta) == "state"  # a subclass is not its base
    assert c.kind_of(m.DetectionsMeta) == "detections" and c.kind_of(m.MapMeta) == "map"
    assert c.kind_of(m.VlmAnswerMeta) == c.RAW and c.kind_of(None) == c.RAW


def test_obs_gives_images_calibration_pose_and_transforms() -> None:
    rgb = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    depth = np.linspace(0, 5, 24, dtype=np.float32).reshape(4, 6)
    out = dict(c.convert("obs", "obs", {"rgb": rgb, "depth": depth, "pose": np.array([1.0, 2.0, 0.5, -0.3])},
                         _obs_meta(), 1.25))
    assert set(out) == {"/obs/rgb", "/obs/depth", "/obs/calibration", "/obs/pose", "/obs/tf", "/obs/camera_tf"}
    img = out["/obs/rgb"]
    assert img.encode() == c.rgb_image(rgb, c.stamp(1.25)).encode()
    assert bytes(rgb.tobytes()) in img.encode()  # the pixels travel as they are
    assert np.frombuffer(depth.tobytes(), "<f4").tobytes() in out["/obs/depth"].encode()
    f = (6 / 2) / math.tan(math.radians(CAMERA.hfov_deg) / 2)
    assert out["/obs/calibration"].encode() == c.calibration(6, 4, CAMERA.hfov_deg, c.stamp(1.25)).encode()
    assert f > 0
    # world (x, z) = (1, 2) facing yaw 0.5 is (-2, -1) in the z-up world frame, same yaw
    want = c.PoseInFrame(timestamp=c.stamp(1.25), frame_id="world", pose=c._pose(-2.0, -1.0, 0.5))
    assert out["/obs/pose"].encode() == want.encode()


def test_camera_rotation_is_the_optical_frame() -> None:
    r = c.camera_rotation(0.0)
    assert np.allclose(r[:, 2], [1, 0, 0]) and np.allclose(r[:, 0], [0, -1, 0]) and np.allclose(r[:, 1], [0, 0, -1])
    up = c.camera_rotation(math.radians(30))  # looking up: forward rises
    assert up[2, 2] == pytest.approx(0.5)
    for pitch in (0.0, 0.4, -1.2):
        x, y, z, w = c.matrix_quaternion(c.camera_rotation(pitch))
        back = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        assert np.allclose(back, c.camera_rotation(pitch))


def test_detections_are_boxes_and_labels_the_target_in_red() -> None:
    meta = m.DetectionsMeta(index=0, n=2, labels=["couch", "chair", "unused"], category="couch",
                            target_labels=["couch"], camera=CAMERA).model_dump(mode="json")
    boxes = np.array([[1, 2, 10, 20], [3, 4, 5, 6], [0, 0, 0, 0]], np.float32)
    [(topic, ann)] = c.convert("detections", "detections", {"boxes": boxes, "scores": np.array([0.9, 0.5, 0])},
                               meta, 2.0)
    assert topic == "/detections/boxes"
    want = c.ImageAnnotations(timestamp=c.stamp(2.0), points=[
        c.PointsAnnotation(timestamp=c.stamp(2.0), type=c.PointsAnnotationType.LineLoop, outline_color=col,
                           thickness=2.0, points=[c.Point2(x=x1, y=y1), c.Point2(x=x2, y=y1), c.Point2(x=x2, y=y2),
                                                  c.Point2(x=x1, y=y2)])
        for (x1, y1, x2, y2), col in (((1, 2, 10, 20), c.TARGET), ((3, 4, 5, 6), c.OTHER))],
        texts=[c.TextAnnotation(timestamp=c.stamp(2.0), position=c.Point2(x=x, y=y), text=t, font_size=12.0,
                                text_color=c.WHITE, background_color=c.SHADE)
               for x, y, t in ((1, 0, "couch 0.90"), (3, 2, "chair 0.50"))])
    assert ann.encode() == want.encode()


def test_the_map_grid_is_the_occupancy_in_the_world_frame() -> None:
    s = 10
    obstacles, explored = np.zeros((s, s), bool), np.zeros((s, s), bool)
    explored[:, :5] = True
    obstacles[2, 7] = True  # row 2 (z grows with r), column 7 (x grows with c)
    occ = c.occupancy(obstacles, explored)
    # the world frame's (x, y) = (-z, -x): its row j (y) runs backwards through the map's columns
    j, i = np.argwhere(occ == 100)[0]
    assert (j, i) == (s - 1 - 7, s - 1 - 2)
    assert (occ == 0).sum() == 50 and (occ == -1).sum() == 49
    [(topic, grid)] = c.convert("map", "map", {"obstacles": obstacles, "explored": explored},
                                {"origin_xz": [0.0, 0.0], "px_per_m": 2.0}, 0.0)
    assert topic == "/map/grid" and occ.tobytes() in grid.encode()


def test_goal_path_frontiers_and_state() -> None:
    g = goal("point", x=1.0, z=2.0)
    assert [t for t, _ in c.convert("goal", "goal", {}, g.meta.model_dump(), 0.0)] == ["/goal/pose"]
    assert c.convert("goal", "goal", {}, goal("spin").meta, 0.0) == []  # only a point goal has a pose
    p = path([(0, 0), (1, 0), (1, 1)])
    [(topic, poses)] = c.convert("path", "path", p.arrays, p.meta, 0.0)
    assert topic == "/path/poses" and poses.encode().count(b"world") == 1
    assert len(c.path("path", p.arrays, p.meta, 0.0)[0][1].encode()) > len(
        c.path("path", p.arrays, {"n": 1}, 0.0)[0][1].encode())
    [(topic, _)] = c.convert("frontiers", "frontiers", {"waypoints": np.ones((4, 2))}, {"n": 2}, 0.0)
    assert topic == "/frontiers/points"
    st = state(5, pose=(1.0, 2.0, 0.3, 0.0))
    assert [t for t, _ in c.convert("state", "state", st.arrays, st.meta, 0.0)] == ["/state/pose", "/state/tf"]
    assert c.convert(c.RAW, "x", {}, None, 0.0) == []


def test_raw_messages_round_trip_exactly() -> None:
    layout = (ArraySpec("rgb", "uint8", (2, 3, 3)), ArraySpec("pose", "float64", (4,)),
              ArraySpec("mask", "bool", (3, 5)))  # 15 bits: packed into 2 bytes
    arrays = {"rgb": np.arange(18, dtype=np.uint8).reshape(2, 3, 3), "pose": np.array([1.0, -2.0, 0.5, 0.0]),
              "mask": np.random.default_rng(0).random((3, 5)) > 0.5}
    meta = {"index": 3, "labels": ["a", "b"], "x": 0.1, "nested": {"k": [1, 2]}}
    back = raw.decode(raw.encode(7, 123456789, 1.5, 42, meta, arrays, layout), layout)
    assert (back.seq, back.write_ns, back.sim_time, back.frame_id, back.meta) == (7, 123456789, 1.5, 42, meta)
    assert all(back.arrays[k].tobytes() == v.tobytes() and back.arrays[k].shape == v.shape
               and back.arrays[k].dtype == v.dtype for k, v in arrays.items())
    assert raw.decode(raw.encode(1, 2, 0.0, 0, None, {}, ()), ()).meta is None
    with pytest.raises(raw.RawFormatError):
        raw.decode(b"\x93garbage", layout)
    with pytest.raises(raw.RawFormatError):
        raw.decode(raw.encode(1, 2, 0.0, 0, None, arrays, layout), layout[:1])
    lay = raw.parse_layout(raw.layout_bytes("obs", "ring", raw.MessageSpec(layout, meta_max=100)))
    assert (lay.channel, lay.kind, lay.arrays, lay.meta_max) == ("obs", "ring", layout, 100)
    with pytest.raises(raw.RawFormatError):
        raw.parse_layout(b"{}")
