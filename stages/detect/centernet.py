"""`centernet`: the COCO-80 MobileNetV3-CenterNet of the npm package @vladmandic/human, run by our
TF.js graph runner on torch (stages.detect.tfjs): no TensorFlow, no Node at run time.

Pre- and post-processing follow human's src/object/centernet.ts: the RGB frame (0..255) is resized
bilinearly to the model's 512x512 input as tf.image.resizeBilinear does; the graph's own top-k
gives 100 candidates (x1, y1, x2, y2 in input pixels, score, class); candidates under the
threshold are dropped and the rest pass a non-maximum suppression at IoU 0.4, as human does.
One change, measured in `python -m bench.perception`: by default the frame is letterboxed (padded
to a square, bottom rows black) rather than stretched, so objects keep the aspect ratio the model
was trained on; `fit="stretch"` is human's behaviour.

Query readout (`set_queries`): a detector told what it looks for reads the matched COCO channels
of the class heatmap (`tower_0/keypoints`, 128x128x80 after the sigmoid) directly, at each
label's own threshold (QUERY_THRESHOLDS), with the graph's own decoding: a peak is a cell equal to
the 3x3 max-pool of its channel, its box is the cell centre (x4 input pixels) minus/plus `wh`.
Those detections replace the top-k ones of the queried labels; the other labels stay as top-k.
A target that is seen but loses the argmax, or scores under 0.25, is found this way; its false
positives are left to the VLM's verification.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import cv2
import numpy as np
import torch

from pipeline.errors import UserError
from stages.detect.base import Detections, FrameInput
from stages.detect.centernet_model import COCO_LABELS, DETECTIONS, INPUT, KEYPOINTS, WH, load_centernet
from stages.detect.centernet_model import preprocess as resize_to_input
from stages.detect.cpu_bf16 import bf16_convolutions, native_bf16

__all__ = ["AUTO_RUNNERS", "COCO_LABELS", "QUERY_THRESHOLDS", "RUNNERS", "RUNNER_NAMES", "CenterNetDetector", "Heads",
           "postprocess", "preprocess", "query_readout", "resolve_runner"]

# Runner presets: name -> (tfjs runner variant, square input size). 'reference' is TF.js-faithful;
# the others trade as measured in `python -m bench.perception` (the variants table).
RUNNERS: dict[str, tuple[str, int]] = {
    "reference": ("reference", 512), "fast": ("fast", 512), "bf16": ("bf16", 512),
    "fast-384": ("fast", 384), "bf16-384": ("bf16", 384), "fast-320": ("fast", 320), "bf16-320": ("bf16", 320),
}
# Presets resolved on the machine (stages.detect.cpu_bf16): name -> (with native bf16, without).
AUTO_RUNNERS: dict[str, tuple[str, str]] = {"auto-320": ("bf16-320", "fast-320"), "auto-512": ("bf16", "fast")}
RUNNER_NAMES: tuple[str, ...] = (*RUNNERS, *AUTO_RUNNERS)

# Per-label thresholds of the query readout, per runner (the heatmap's values move with the input
# size), chosen by `python -m bench.query_thresholds --runner R` on the lit renders of scenes 201-208,
# which the perception benchmark does not report on (the lowest threshold keeping precision >= 0.6
# there); a runner not listed uses the reference's, a label not listed QUERY_DEFAULT. All of them on
# the current scenes (furniture facing the room, TVs on stands, whole doorways; 159 renders):
# reference and fast-320 on an AVX2 CPU, fast-384 and bf16-320 on one with AVX512-BF16 (bf16-320's
# earlier set, from the scenes before both generator fixes, had bed at 0.41: beds went unseen); bf16
# and bf16-384 (and fast, which chose the reference's own set) on the AVX512-BF16 one.
QUERY_THRESHOLDS: dict[str, dict[str, float]] = {
    "reference": {"couch": 0.18, "bed": 0.33, "toilet": 0.23, "tv": 0.14, "chair": 0.22, "potted plant": 0.19},
    "bf16": {"couch": 0.18, "bed": 0.29, "toilet": 0.22, "tv": 0.14, "chair": 0.21, "potted plant": 0.18},
    "bf16-320": {"couch": 0.15, "bed": 0.24, "toilet": 0.26, "tv": 0.11, "chair": 0.26, "potted plant": 0.22},
    "fast-320": {"couch": 0.15, "bed": 0.26, "toilet": 0.28, "tv": 0.12, "chair": 0.25, "potted plant": 0.20},
    "fast-384": {"couch": 0.17, "bed": 0.25, "toilet": 0.25, "tv": 0.13, "chair": 0.24, "potted plant": 0.19},
    "bf16-384": {"couch": 0.17, "bed": 0.29, "toilet": 0.31, "tv": 0.12, "chair": 0.24, "potted plant": 0.18},
}
QUERY_DEFAULT = 0.15
QUERY_PEAKS = 20  # per channel, best first, before the NMS
STRIDE = 4  # input pixels per heatmap cell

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


@dataclass
class Heads:
    """One frame's graph outputs and the geometry to map them back to the image."""

    raw: np.ndarray  # (100, 6) the graph's top-k rows
    keypoints: np.ndarray  # (128, 128, 80) class heatmap after the sigmoid
    wh: np.ndarray  # (128, 128, 4) left, top, right, bottom extents in input pixels
    width: int
    height: int
    sx: float
    sy: float


def peaks(heat: np.ndarray) -> np.ndarray:
    """Boolean (H, W): cells equal to their 3x3 neighbourhood's max (SAME padding), as the graph's
    MaxPool + Equal: a plateau keeps all its cells."""
    pooled = cv2.dilate(np.ascontiguousarray(heat, np.float32), np.ones((3, 3), np.uint8),
                        borderType=cv2.BORDER_CONSTANT, borderValue=-np.inf)
    return heat == pooled


def query_readout(heads: Heads, thresholds: Mapping[int, float], iou: float = 0.4,
                  max_peaks: int = QUERY_PEAKS) -> Detections:
    """Detections of the given COCO channels (index -> threshold) read from the heatmap: peaks at or
    over their threshold, boxes from `wh`, peaks outside the image (letterbox padding) dropped, NMS
    at `iou` within each channel."""
    boxes, scores, labels = [], [], []
    limit = np.array([heads.width, heads.height, heads.width, heads.height], np.float32)
    scale = np.array([heads.sx, heads.sy, heads.sx, heads.sy], np.float32)
    for c, thr in sorted(thresholds.items()):
        heat = heads.keypoints[..., c]
        ys, xs = np.nonzero(peaks(heat) & (heat >= thr))
        if len(ys) == 0:
            continue
        order = np.argsort(-heat[ys, xs], kind="stable")[:max_peaks]
        ys, xs = ys[order], xs[order]
        cx, cy = xs * float(STRIDE), ys * float(STRIDE)
        inside = (cx * heads.sx < heads.width) & (cy * heads.sy < heads.height)
        ys, xs, cx, cy = ys[inside], xs[inside], cx[inside], cy[inside]
        if len(ys) == 0:
            continue
        e = heads.wh[ys, xs]
        b = np.stack([cx - e[:, 0], cy - e[:, 1], cx + e[:, 2], cy + e[:, 3]], axis=1).astype(np.float32)
        b = np.clip(b * scale, 0, limit)
        s = heat[ys, xs].astype(np.float32)
        ok = (b[:, 2] > b[:, 0]) & (b[:, 3] > b[:, 1])
        b, s = b[ok], s[ok]
        if len(b) == 0:
            continue
        xywh = np.column_stack([b[:, :2], b[:, 2:] - b[:, :2]]).tolist()
        picked = np.asarray(cv2.dnn.NMSBoxes(xywh, s.tolist(), 0.0, iou), int).reshape(-1)
        boxes.append(b[picked])
        scores.append(s[picked])
        labels += [COCO_LABELS[c]] * len(picked)
    if not labels:
        return Detections()
    out = Detections(np.concatenate(boxes), np.concatenate(scores), labels)
    return out.select(np.argsort(-out.scores, kind="stable"))


def merge_readouts(topk: Detections, query: Detections, queried: set[str]) -> Detections:
    """The top-k detections of labels not queried, then the query readout's, best first."""
    rest = topk.select(np.array([lab not in queried for lab in topk.labels], bool))
    both = Detections(np.concatenate([rest.boxes, query.boxes]), np.concatenate([rest.scores, query.scores]),
                      rest.labels + query.labels)
    return both.select(np.argsort(-both.scores, kind="stable"))


def resolve_runner(runner: str) -> str:
    """The RUNNERS preset that `runner` names on this CPU: an AUTO_RUNNERS name picks bf16 only where
    the CPU has it natively; a bf16 preset where oneDNN cannot run bf16 at all is a one-line error."""
    if runner in AUTO_RUNNERS:
        with_bf16, without = AUTO_RUNNERS[runner]
        return with_bf16 if native_bf16() else without
    if runner not in RUNNERS:
        raise UserError(f"centernet: runner must be one of {', '.join(RUNNER_NAMES)}, not {runner!r}")
    if RUNNERS[runner][0] == "bf16" and not bf16_convolutions():
        raise UserError(f"centernet: runner {runner!r} needs bfloat16 convolutions (AMX, AVX512-BF16 or "
                        f"AVX512-BW/VL/DQ), which this CPU ({torch.backends.cpu.get_cpu_capability()}) lacks: "
                        f"use 'auto-320' or a 'fast' runner")
    return runner


def query_thresholds(labels: list[str] | tuple[str, ...], runner: str = "reference") -> dict[int, float]:
    """COCO channel -> readout threshold for the labels that are COCO labels (others are ignored)."""
    own = QUERY_THRESHOLDS.get(runner, QUERY_THRESHOLDS["reference"])
    return {COCO_LABELS.index(lab): own.get(lab, QUERY_DEFAULT) for lab in labels if lab in COCO_LABELS}


class CenterNetDetector:
    name = "centernet"

    def __init__(self, root: Path | None = None, threshold: float = 0.25, threads: int | None = None,
                 fit: str = "letterbox", runner: str = "reference") -> None:
        if fit not in ("letterbox", "stretch"):
            raise ValueError(f"centernet: fit must be 'letterbox' or 'stretch', not {fit!r}")
        runner = resolve_runner(runner)
        if threads:
            torch.set_num_threads(threads)
        variant, self.size = RUNNERS[runner]
        self.runner = runner  # resolved: never an AUTO_RUNNERS name
        self.model = load_centernet(root, self.size, variant)
        self.threshold = threshold
        self.fit = fit

    @property
    def vocabulary(self) -> tuple[str, ...]:
        return COCO_LABELS

    # COCO channel -> threshold of the query readout; empty: top-k only
    queries: Mapping[int, float] = MappingProxyType({})

    def set_queries(self, queries: list[str]) -> None:
        """Read these COCO labels (matched by the caller, stages.detect.vocab) from the heatmap at
        their own thresholds, beside the top-k of the rest; unknown names are ignored, [] clears."""
        self.queries = query_thresholds(queries, self.runner)

    def heads(self, frame: FrameInput) -> Heads:
        """The graph's top-k rows, heatmap and `wh` for one frame (one run of the graph)."""
        h, w = frame.rgb.shape[:2]
        x, sx, sy = preprocess(frame.rgb, self.size, self.fit)
        out = self.model.run({INPUT: x}, [DETECTIONS, KEYPOINTS, WH])
        return Heads(out[DETECTIONS][0], out[KEYPOINTS][0], out[WH][0], w, h, sx, sy)

    def topk(self, heads: Heads) -> Detections:
        return postprocess(heads.raw, heads.width, heads.height, heads.sx, heads.sy, self.threshold)

    def detect(self, frame: FrameInput) -> Detections:
        if not self.queries:
            h, w = frame.rgb.shape[:2]
            x, sx, sy = preprocess(frame.rgb, self.size, self.fit)
            raw = self.model.run({INPUT: x}, [DETECTIONS])[DETECTIONS][0]
            return postprocess(raw, w, h, sx, sy, self.threshold)
        heads = self.heads(frame)
        queried = {COCO_LABELS[c] for c in self.queries}
        return merge_readouts(self.topk(heads), query_readout(heads, self.queries), queried)
