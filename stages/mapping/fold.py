"""One frame's detections folded into the object graph: each mask back-projected with the depth and
camera pose it was detected on (pure; the mapper stage and the verifiers' calibration share it)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from stages.common.messages import CameraMeta
from stages.mapping.object_graph import ObjectGraph
from stages.mapping.projection import back_project


def fold_detections(graph: ObjectGraph, labels: Sequence[str], scores: np.ndarray, boxes: np.ndarray,
                    masks: np.ndarray, depth: np.ndarray, pose: np.ndarray, cam: CameraMeta, frame_id: int,
                    max_points: int, rng_for: Callable[[int], np.random.Generator]) -> None:
    """Fold detection i (label, score, box, mask) of the frame `frame_id`; a mask of more than
    `max_points` pixels is subsampled with `rng_for(i)` (keyed by the detection, so no shared stream)."""
    h, w = depth.shape
    for i, label in enumerate(labels):
        mask = np.asarray(masks[i])
        if not mask.any():
            continue
        x1, y1, x2, y2 = (float(v) for v in boxes[i])
        pts = back_project(depth, cam.hfov_deg, (pose[0], cam.floor_y + cam.height, pose[1]), pose[2], pose[3],
                           mask=mask, min_depth=cam.min_depth, max_depth=cam.max_depth)
        if len(pts) > max_points:
            pts = pts[rng_for(i).choice(len(pts), max_points, replace=False)]
        edge = x1 <= 1 or y1 <= 1 or x2 >= w - 1 or y2 >= h - 1  # VLFM: cut off by the frame
        graph.add_detection(label, float(scores[i]), pts, frame_id, pose, provisional=edge,
                            camera_y=cam.floor_y + cam.height, floor_y=cam.floor_y, box=(x1, y1, x2, y2))
