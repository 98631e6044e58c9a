"""The mapper stage on its own: frames and detections in, map, frontiers and object graph out."""

from __future__ import annotations

import logging

import msgpack
import numpy as np
import pytest

from pipeline.stage import Received, received
from shm.layout import CellLayout
from stages.common import messages as m
from stages.mapping.stage import MapperParams, MapperStage
from tests.stages.builders import CAMERA, LIMITS

H, W, K, S, F = 60, 80, 2, 400, 8
OBJECTS_META_MAX = 8192


def wall_depth() -> np.ndarray:
    return np.full((H, W), 3.0, np.float32)  # a wall 3 m ahead fills the view


def obs(pose: tuple[float, float, float, float], frame: int, index: int = 0) -> Received:
    meta = m.ObsMeta(index=index, episode=str(index), step=frame, scene="s", category="tv", sim_time=0.0,
                     done=False, cmd_step=-1, collided=False, limits=LIMITS, camera=CAMERA)
    return received({"depth": wall_depth(), "pose": np.array(pose)}, meta, seq=frame)


def detections(pose: tuple[float, float, float, float], frame: int, read_only: bool = False) -> Received:
    masks = np.zeros((K, H, W), bool)
    masks[0, 20:40, 30:50] = True
    boxes = np.zeros((K, 4), np.float32)
    boxes[0] = [30, 20, 50, 40]
    arrays = {"boxes": boxes, "scores": np.array([0.8, 0.0], np.float32), "masks": masks, "depth": wall_depth(),
              "pose": np.array(pose)}
    for a in arrays.values():  # what `inputs: borrow` hands a stage: views it may not write
        a.setflags(write=not read_only)
    meta = m.DetectionsMeta(n=1, labels=["tv"], index=0, episode="0", category="tv", target_labels=["tv"],
                            camera=CAMERA)
    return received(arrays, meta, seq=frame)


def mapper(params: MapperParams | None = None) -> MapperStage:
    return MapperStage.for_test(params or MapperParams(), {"H": H, "W": W, "K": K, "S": S, "F": F},
                                meta_max=OBJECTS_META_MAX)


def test_maps_frontiers_and_a_confirmed_object_after_three_views() -> None:
    s = mapper()
    poses = [(0.0, 0.0, 0.0, 0.0), (0.3, 0.0, 0.0, 0.0), (0.6, 0.0, 0.0, 0.0)]
    for i, pose in enumerate(poses):
        out = s.step({"obs": obs(pose, i + 1), "detections": detections(pose, i + 1)})
        for name, o in out.items():
            CellLayout.of(s.ctx.writes[name]).check_arrays(o.arrays, name)
    assert out["map"].arrays["obstacles"].any() and out["map"].arrays["explored"].any()
    assert out["frontiers"].meta.n >= 1
    (obj,) = out["objects"].meta.objects
    assert obj.label == "tv" and obj.n_views == 3 and obj.confirmed
    assert obj.centroid[2] < -2.5  # 3 m ahead of a camera facing -z


@pytest.mark.parametrize(("translation_m", "views"), [(0.25, 1), (0.1, 3)])
def test_a_distinct_view_is_as_far_as_the_params_say(translation_m: float, views: int) -> None:
    s = mapper(MapperParams(view_min_translation_m=translation_m))
    for i in range(3):  # 0.12 m steps: distinct at the paper's 0.1 m, not at 0.25 m
        pose = (0.12 * i, 0.0, 0.0, 0.0)
        out = s.step({"obs": obs(pose, i + 1), "detections": detections(pose, i + 1)})
    (obj,) = out["objects"].meta.objects
    assert obj.n_views == views and obj.confirmed == (views == 3)


def test_the_same_detection_message_is_folded_once_and_a_new_episode_starts_empty() -> None:
    s = mapper()
    pose = (0.0, 0.0, 0.0, 0.0)
    d = detections(pose, 1)
    s.step({"obs": obs(pose, 1), "detections": d})
    out = s.step({"obs": obs((0.5, 0.0, 0.0, 0.0), 2), "detections": d})  # stale: same frame id
    assert out["objects"].meta.objects[0].n_views == 1
    out = s.step({"obs": obs(pose, 3, index=1), "detections": d})  # detections of the old episode
    assert out["objects"].meta.objects == [] and out["objects"].meta.index == 1


def test_the_map_is_centred_on_the_episode_start_far_from_the_world_origin() -> None:
    s = mapper()  # a 400 px map at 20 px/m spans 20 m: (40, -35) would be off a map centred on (0, 0)
    out = s.step({"obs": obs((40.0, -35.0, 0.0, 0.0), 1)})
    assert out["map"].meta.origin_xz == (40.0, -35.0)
    assert out["map"].arrays["obstacles"].any()
    wp = out["frontiers"].arrays["waypoints"][: out["frontiers"].meta.n]
    assert len(wp) and (np.abs(wp - [40.0, -35.0]) < 6).all()


def test_leaving_the_map_is_survived_and_said_once(caplog: pytest.LogCaptureFixture) -> None:
    s = mapper()
    s.step({"obs": obs((0.0, 0.0, 0.0, 0.0), 1)})
    with caplog.at_level(logging.WARNING):
        for i in range(3):  # 30 m away: off a 20 m map centred on the start
            far = (30.0, 0.0, 0.0, 0.0)
            out = s.step({"obs": obs(far, 2 + i), "detections": detections(far, 2 + i)})
    assert sum("off the map" in r.message for r in caplog.records) == 1
    assert out["map"].arrays["obstacles"].any() and out["objects"].meta.objects


def test_borrowed_detections_are_folded_and_the_object_list_fits_its_channel() -> None:
    s = mapper()
    borrowed = detections((0.0, 0.0, 0.0, 0.0), 1, read_only=True)
    out = s.step({"obs": obs((0.0, 0.0, 0.0, 0.0), 1), "detections": borrowed})
    assert len(out["objects"].meta.objects) == 1
    for k in range(300):  # far more objects than 8 KiB of meta can list
        s.graph.add_detection(f"thing{k}", 0.5, np.array([[k * 1.0, 1.0, -10.0]] * 5), 100 + k, (0.0, 0.0, 0.0, 0.0))
    out = s.step({"obs": obs((0.0, 0.0, 0.0, 0.0), 2)})
    meta = out["objects"].meta
    assert meta.total == 301 and 0 < len(meta.objects) < 301
    assert len(msgpack.packb(meta.model_dump(mode="json"))) <= OBJECTS_META_MAX
