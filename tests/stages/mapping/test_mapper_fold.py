"""`fold: detections`: the mapper takes the loop's one frame from its detections message (depth,
pose, boxes) and stamps the map with that frame's step; obs is not needed."""

from __future__ import annotations

import numpy as np

from pipeline.stage import received
from stages.common import messages as m
from stages.mapping.stage import MapperParams, MapperStage
from tests.stages.builders import CAMERA

H, W, K, S, F = 60, 80, 2, 400, 8


def detections(pose: tuple[float, float, float, float], frame: int) -> object:
    masks = np.zeros((K, H, W), bool)
    masks[0, 20:40, 30:50] = True
    boxes = np.zeros((K, 4), np.float32)
    boxes[0] = [30, 20, 50, 40]
    arrays = {"boxes": boxes, "scores": np.array([0.8, 0.0], np.float32), "masks": masks,
              "depth": np.full((H, W), 3.0, np.float32), "pose": np.array(pose)}
    meta = m.DetectionsMeta(n=1, labels=["tv"], index=0, episode="0", category="tv", target_labels=["tv"],
                            camera=CAMERA)
    return received(arrays, meta, seq=frame, frame_id=10 * frame)


def test_each_detections_message_is_the_frame_for_map_and_graph() -> None:
    s = MapperStage.for_test(MapperParams(fold="detections"), {"H": H, "W": W, "K": K, "S": S, "F": F},
                             meta_max=8192)
    for i, x in enumerate((0.0, 0.3, 0.6)):
        out = s.step({"obs": None, "detections": detections((x, 0.0, 0.0, 0.0), i + 1)})
        assert out["map"].meta.step == 10 * (i + 1)  # the detected frame's step, not a newer obs's
    assert out["map"].arrays["obstacles"].any() and out["frontiers"].meta.n >= 1
    (obj,) = out["objects"].meta.objects
    assert obj.confirmed and obj.n_views == 3
    reads, _ = MapperStage.ports(MapperParams(fold="detections"))
    assert not reads["obs"].required and reads["detections"].required  # a loop graph maps no obs to it
