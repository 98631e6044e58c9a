"""The CenterNet detector of @vladmandic/human (MobileNetV3 CenterNet, COCO-80) on the TF.js graph runner.

`centernet_raw` does what human's `object/centernet.ts` does before its NMS: resize the RGB image to
the model's 512x512 with `tf.image.resizeBilinear` defaults (legacy mode: no align_corners, no
half_pixel_centers), feed float 0..255 (the graph has no normalisation: its first op is the conv),
and fetch `tower_0/detections`: 100 rows of x1, y1, x2, y2 (input pixels), score, class (0..79 into
COCO_LABELS), sorted by score.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from pipeline.errors import UserError
from stages.detect.assets import centernet_model_json
from stages.detect.tfjs import GraphModel, read_model_files, resize_bilinear

INPUT = "tower_0/images"
DETECTIONS = "tower_0/detections"
KEYPOINTS = "tower_0/keypoints"
WH = "tower_0/wh"
OUTPUTS = (DETECTIONS, KEYPOINTS, WH)

# human's src/object/labels.ts, in order (class index = position).
COCO_LABELS: tuple[str, ...] = (
    "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat", "traffic light",
    "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat", "dog", "horse", "sheep", "cow",
    "elephant", "bear", "zebra", "giraffe", "backpack", "umbrella", "handbag", "tie", "suitcase", "frisbee",
    "skis", "snowboard", "sports ball", "kite", "baseball bat", "baseball glove", "skateboard", "surfboard",
    "tennis racket", "bottle", "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple",
    "sandwich", "orange", "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair", "couch",
    "potted plant", "bed", "dining table", "toilet", "tv", "laptop", "mouse", "remote", "keyboard", "cell phone",
    "microwave", "oven", "toaster", "sink", "refrigerator", "book", "clock", "vase", "scissors", "teddy bear",
    "hair drier", "toothbrush",
)


# The graph bakes its 512x512 geometry into five int32 constants: the three FPN upsampling sizes
# (input/16, /8, /4), the output width used to turn top-k indices into rows and columns, and the
# flattened wh grid the boxes are gathered from.
_GEOMETRY = {
    "tower_0/CenternetHead/c5_upsample/up_sampling2d/mul": lambda s: [s // 16, s // 16],
    "tower_0/CenternetHead/c4_upsample/up_sampling2d_1/mul": lambda s: [s // 8, s // 8],
    "tower_0/CenternetHead/c3_upsample/up_sampling2d_2/mul": lambda s: [s // 4, s // 4],
    "tower_0/strided_slice_6": lambda s: s // 4,
    "tower_0/BatchGather/concat": lambda s: [(s // 4) ** 2, 4],
}


def load_centernet(root: Path | None = None, input_size: int = 512, variant: str = "reference") -> GraphModel:
    """The cached CenterNet graph model (UserError if `make assets` has not fetched it).

    `variant` picks the runner (stages.detect.tfjs.fast): 'reference' (TF.js-faithful), 'fast'
    (oneDNN convs with fused epilogues, float32) or 'bf16' (the same in bfloat16, heads in float32).

    `input_size` other than 512 (a multiple of 32) re-targets the graph's baked geometry constants so
    the fully convolutional net runs on smaller square inputs; experimental: TF.js can only check 512,
    and the model was trained at 512. Boxes are then in input_size pixels.
    """
    path = centernet_model_json(root)
    if input_size == 512:
        return GraphModel.load(path, variant)
    if input_size < 64 or input_size % 32:
        raise UserError(f"CenterNet input size {input_size}: use a multiple of 32 (>= 64)")
    spec, weights = read_model_files(path)
    nodes = {n["name"]: n for n in spec["modelTopology"]["node"]}
    dims = nodes[INPUT]["attr"]["shape"]["shape"]["dim"]
    dims[1]["size"] = dims[2]["size"] = str(input_size)
    for name, value in _GEOMETRY.items():
        old = weights[name]
        if old.reshape(-1).tolist() != np.reshape(value(512), -1).tolist():
            raise UserError(f"{path.name}: {name} is {old.tolist()}, not the 512x512 geometry this patch expects")
        weights[name] = np.asarray(value(input_size), np.int32).reshape(old.shape)
    return GraphModel(spec, weights, path.name, variant)


def input_size(model: GraphModel) -> tuple[int, int]:
    """The (height, width) the graph was exported for (512x512)."""
    shape = model.input_shape(INPUT)
    if shape is None or len(shape) != 4 or shape[1] <= 0 or shape[2] <= 0:
        return 512, 512
    return shape[1], shape[2]


def preprocess(rgb: np.ndarray, size: tuple[int, int] = (512, 512)) -> torch.Tensor:
    """(1, H, W, 3) float32 0..255 at `size`: tf.image.resizeBilinear with default args, as human does."""
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an HxWx3 RGB image, got shape {rgb.shape}")
    x = torch.from_numpy(np.asarray(rgb)).unsqueeze(0).to(torch.float32)
    if tuple(rgb.shape[:2]) == tuple(size):
        return x
    return resize_bilinear(x.permute(0, 3, 1, 2), size).permute(0, 2, 3, 1)


def centernet_outputs(model: GraphModel, rgb: np.ndarray, outputs: tuple[str, ...] = OUTPUTS
                      ) -> dict[str, np.ndarray]:
    """The named graph outputs for one RGB image (any size; resized to the graph's input size)."""
    return model.run({INPUT: preprocess(rgb, input_size(model))}, list(outputs))


def centernet_raw(model: GraphModel, rgb: np.ndarray) -> np.ndarray:
    """(100, 6) float32: x1, y1, x2, y2 in 512x512 input pixels, score, class index; before human's NMS."""
    return centernet_outputs(model, rgb, (DETECTIONS,))[DETECTIONS][0]
