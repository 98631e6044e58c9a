"""Best views: the object graph remembers the frame and box an object was best seen in (firm over
provisional, then score), through merges; the mapper keeps that frame's pixels and carries the
candidates' best-view frames in the objects message's `views` rows."""

from __future__ import annotations

import numpy as np

from pipeline.stage import Received, received
from shm.layout import CellLayout
from stages.common import messages as m
from stages.mapping.object_graph import ObjectGraph
from stages.mapping.stage import MapperParams, MapperStage
from stages.mapping.views import FrameKeeper
from tests.stages.builders import CAMERA, LIMITS, noise_frame

H, W, K, S, F = 60, 80, 2, 400, 8
POSES = [(0.0, 0.0, 0.0, 0.0), (0.3, 0.0, 0.0, 0.0), (0.6, 0.0, 0.0, 0.0), (0.9, 0.0, 0.0, 0.0)]


def blob(z: float = -3.0, n: int = 400, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([0.0, 0.5, z]) + rng.uniform(-0.2, 0.2, (n, 3))


def test_the_graph_keeps_the_best_detection_through_merges() -> None:
    g = ObjectGraph()
    a = g.add_detection("tv", 0.6, blob(), 1, POSES[0], box=(1, 2, 3, 4))
    g.add_detection("tv", 0.9, blob(seed=1), 2, POSES[1], provisional=True, box=(5, 6, 7, 8))
    assert g.get(a).best.frame_id == 1  # a provisional view (far, or cut by the edge) never beats a firm one
    g.add_detection("tv", 0.7, blob(seed=2), 3, POSES[2], box=(9, 10, 11, 12))
    g.add_detection("tv", 0.65, blob(seed=3), 4, POSES[3], box=(0, 0, 1, 1))
    assert (g.get(a).best.frame_id, g.get(a).best.box) == (3, (9.0, 10.0, 11.0, 12.0))
    b = g.add_detection("tv", 0.95, blob(z=-4.2, seed=4), 5, POSES[0], box=(20, 20, 30, 30))
    assert b != a
    bridge = blob(z=-3.6, n=4000, seed=5)
    bridge[:, 2] = np.linspace(-4.1, -3.0, len(bridge))  # shares voxels with both
    g.add_detection("tv", 0.5, bridge, 6, POSES[1], box=(2, 2, 3, 3))
    (obj,) = g.objects()
    assert obj.best.frame_id == 5  # the better of the two merged objects' best views
    (msg,) = g.to_message()
    assert msg["best_view"] == {"frame_id": 5, "score": 0.95, "box": [20.0, 20.0, 30.0, 30.0]}


def test_the_keeper_holds_named_frames_and_forgets_old_unnamed_ones() -> None:
    k = FrameKeeper(recent=2, max_kept=2)
    for f in range(1, 4):
        k.add(f, np.full((2, 2, 3), f, np.uint8))
    assert k.get(1) is None and k.get(3)[0, 0, 0] == 3  # fell out of the recent frames
    k.retain([2, 3, 2])
    for f in range(4, 8):
        k.add(f, np.full((2, 2, 3), f, np.uint8))
    assert k.get(2)[0, 0, 0] == 2 and k.get(3)[0, 0, 0] == 3  # named: kept however old
    k.retain([7, 3, 2])  # at most 2 kept: the first named win
    assert k.get(2) is None and k.get(3) is not None


def obs(frame: int, rgb: np.ndarray) -> Received:
    meta = m.ObsMeta(index=0, episode="0", step=frame, scene="s", category="tv", sim_time=0.0, done=False,
                     cmd_step=-1, collided=False, limits=LIMITS, camera=CAMERA)
    return received({"depth": np.full((H, W), 3.0, np.float32), "pose": np.array(POSES[frame % 4]), "rgb": rgb},
                    meta, seq=frame, frame_id=frame)


def detections(frame: int, score: float, label: str = "tv") -> Received:
    masks = np.zeros((K, H, W), bool)
    masks[0, 20:40, 30:50] = True
    boxes = np.zeros((K, 4), np.float32)
    boxes[0] = [30, 20, 50, 40 + frame]
    meta = m.DetectionsMeta(n=1, labels=[label], index=0, episode="0", category="tv", target_labels=["tv"],
                            camera=CAMERA)
    return received({"boxes": boxes, "scores": np.array([score, 0.0], np.float32), "masks": masks,
                     "depth": np.full((H, W), 3.0, np.float32), "pose": np.array(POSES[frame % 4])},
                    meta, seq=frame, frame_id=frame)


def test_the_objects_message_carries_the_best_view_frame_of_each_candidate() -> None:
    s = MapperStage.for_test(MapperParams(best_views=2), {"H": H, "W": W, "K": K, "S": S, "F": F}, meta_max=8192)
    assert s.ctx.dims["V"] == 2 and s.views.shape == (2, H, W, 3)
    frames = {f: noise_frame(H, W, seed=f) for f in range(1, 5)}
    scores = {1: 0.6, 2: 0.9, 3: 0.7, 4: 0.5}
    for f in range(1, 5):
        out = s.step({"obs": obs(f, frames[f]), "detections": detections(f, scores[f])})
        CellLayout.of(s.ctx.writes["objects"]).check_arrays(out["objects"].arrays, "objects")
    (obj,) = out["objects"].meta.objects
    bv = obj.best_view
    assert (bv.frame_id, bv.row, bv.score) == (2, 0, 0.9) and bv.box == (30.0, 20.0, 50.0, 42.0)
    views = out["objects"].arrays["views"]
    assert np.array_equal(views[0], frames[2]) and not views[1].any()
    # a detection whose frame the mapper never saw (no obs of it): the view stays, its pixels are kept
    out = s.step({"obs": obs(5, noise_frame(H, W, seed=5)), "detections": detections(9, 0.99)})
    (obj,) = out["objects"].meta.objects
    assert (obj.best_view.frame_id, obj.best_view.row) == (9, -1) and not out["objects"].arrays["views"].any()


def test_the_objects_message_carries_the_newest_frame_of_each_heading_sector() -> None:
    s = MapperStage.for_test(MapperParams(looks=4, look_size=(30, 40)), {"H": H, "W": W, "K": K, "S": S, "F": F},
                             meta_max=8192)
    frames = {f: np.full((H, W, 3), 10 * f, np.uint8) for f in range(1, 4)}
    for f, yaw in ((1, 0.1), (2, np.pi / 2 + 0.1), (3, 0.2)):  # frame 3 faces where frame 1 did
        o = obs(f, frames[f])
        o.arrays["pose"][2] = yaw
        out = s.step({"obs": o, "detections": None})
    CellLayout.of(s.ctx.writes["objects"]).check_arrays(out["objects"].arrays, "objects")
    looks = {lk.row: lk for lk in out["objects"].meta.looks}
    assert sorted(looks) == [0, 1] and (looks[0].frame_id, looks[1].frame_id) == (3, 2)
    assert looks[1].pose[2] == np.pi / 2 + 0.1 and looks[0].hfov_deg == CAMERA.hfov_deg
    arr = out["objects"].arrays["looks"]
    assert arr.shape == (4, 30, 40, 3) and (arr[0] == 30).all() and (arr[1] == 20).all() and not arr[2:].any()
