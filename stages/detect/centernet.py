"""`centernet`: the COCO-80 MobileNetV3-CenterNet of the npm package @vladmandic/human, run by our
TF.js graph runner on torch (stages.detect.tfjs): no TensorFlow, no Node at run time.

Pre- and post-processing follow human's src/object/centernet.ts: the RGB frame (0..255) is resized
bilinearly to the model's 512x512 input as tf.image.resizeBilinear does; the graph's own top-k
gives 100 candidates (x1, y1, x2, y2 in input pixels, score, class); candidates under the
threshold are dropped and the rest pass a non-maximum suppression at IoU 0.4, as human does.
One change, measured in `python -m bench.perception`: by default the frame is letterboxed (padded
to a square, bottom rows black) rather than stretched, so objects keep the aspect ratio the model
was trained on; `fit="stretch"` is human's behaviour.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from stages.detect.base import Detections, FrameInput
from stages.detect.centernet_model import COCO_LABELS, DETECTIONS, INPUT, load_centernet
from stages.detect.centernet_model import preprocess as resize_to_input

__all__ = ["COCO_LABELS", "RUNNERS", "CenterNetDetector", "postprocess", "preprocess"]

# Runner presets: name -> (tfjs runner variant, square input size). 'reference' is TF.js-faithful;
# the others trade as measured in `python -m bench.perception` (the variants table).
RUNNERS: dict[str, tuple[str, int]] = {
    "reference": ("reference", 512), "fast": ("fast", 512), "bf16": ("bf16", 512),
    "fast-384": ("fast", 384), "bf16-384": ("bf16", 384), "bf16-320": ("bf16", 320),
}


def preprocess(rgb: np.ndarray, size: int, fit: str = "letterbox") -> tuple[torch.Tensor, float, float]:
    """(1, size, size, 3) float32 NHWC, values 0..255, resized as tf.image.resizeBilinear does, and
    the (x, y) factors from input pixels back to image pixels."""
    h, w = rgb.shape[:2]
    if fit == "letterbox" and h != w:
        side = max(h, w)
        square = np.zeros((side, side, 3), np.uint8)
        square[:h, :w] = rgb
        rgb, h, w = square, side, side
    return resize_to_input(rgb, (size, size)), w / size, h / size


def postprocess(raw: np.ndarray, width: int, height: int, sx: float, sy: float, threshold: float,
                iou: float = 0.4) -> Detections:
    """(100, 6) graph output to image-pixel detections (factors sx, sy): threshold, then NMS."""
    raw = np.asarray(raw, np.float32).reshape(-1, 6)
    keep = np.isfinite(raw).all(axis=1) & (raw[:, 4] >= threshold)
    raw = raw[keep]
    if len(raw) == 0:
        return Detections()
    scale = np.array([sx, sy, sx, sy], np.float32)
    boxes = np.clip(raw[:, :4] * scale, 0, [width, height, width, height])
    inside = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])  # none wholly in the letterbox padding
    raw, boxes = raw[inside], boxes[inside]
    if len(raw) == 0:
        return Detections()
    xywh = np.column_stack([boxes[:, :2], boxes[:, 2:] - boxes[:, :2]]).tolist()
    # already thresholded above; NMSBoxes keeps only scores strictly over its own threshold
    picked = np.asarray(cv2.dnn.NMSBoxes(xywh, raw[:, 4].tolist(), 0.0, iou), int).reshape(-1)
    picked = picked[np.argsort(-raw[picked, 4])]
    return Detections(boxes[picked], raw[picked, 4], [COCO_LABELS[int(c)] for c in raw[picked, 5]])


class CenterNetDetector:
    name = "centernet"

    def __init__(self, root: Path | None = None, threshold: float = 0.25, threads: int | None = None,
                 fit: str = "letterbox", runner: str = "reference") -> None:
        if fit not in ("letterbox", "stretch"):
            raise ValueError(f"centernet: fit must be 'letterbox' or 'stretch', not {fit!r}")
        if runner not in RUNNERS:
            raise ValueError(f"centernet: runner must be one of {', '.join(RUNNERS)}, not {runner!r}")
        if threads:
            torch.set_num_threads(threads)
        variant, self.size = RUNNERS[runner]
        self.runner = runner
        self.model = load_centernet(root, self.size, variant)
        self.threshold = threshold
        self.fit = fit

    @property
    def vocabulary(self) -> tuple[str, ...]:
        return COCO_LABELS

    def set_queries(self, queries: list[str]) -> None:
        """Closed set: the caller matches queries to COCO labels (stages.detect.vocab)."""

    def detect(self, frame: FrameInput) -> Detections:
        h, w = frame.rgb.shape[:2]
        x, sx, sy = preprocess(frame.rgb, self.size, self.fit)
        raw = self.model.run({INPUT: x}, [DETECTIONS])[DETECTIONS][0]
        return postprocess(raw, w, h, sx, sy, self.threshold)
