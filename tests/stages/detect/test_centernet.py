"""The centernet backend: pre/post-processing around the graph, and detections on a real render."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.errors import UserError
from stages.detect.base import FrameInput
from stages.detect.centernet import COCO_LABELS, CenterNetDetector, postprocess, preprocess
from stages.detect.reference_check import load_fixtures


def raw_rows(*rows: tuple[float, ...]) -> np.ndarray:
    out = np.zeros((100, 6), np.float32)
    out[: len(rows)] = rows
    return out


def test_threshold_nms_and_scaling_back_to_the_image() -> None:
    tv = COCO_LABELS.index("tv")
    raw = raw_rows((100, 100, 200, 200, 0.9, tv), (102, 101, 201, 199, 0.8, tv),  # a duplicate
                   (300, 300, 400, 420, 0.5, COCO_LABELS.index("chair")), (0, 0, 10, 10, 0.1, 0),
                   (100, 420, 200, 500, 0.6, tv),  # wholly in the letterbox padding below the image
                   (400, 0, 450, 40, 0.25, COCO_LABELS.index("bed")))  # exactly at the threshold
    det = postprocess(raw, 320, 240, 320 / 512, 320 / 512, threshold=0.25)
    assert det.labels == ["tv", "chair", "bed"]
    np.testing.assert_allclose(det.boxes[0], [62.5, 62.5, 125, 125])
    np.testing.assert_allclose(det.boxes[1], [187.5, 187.5, 250, 240])  # clipped to the image, not the square


def test_letterbox_keeps_the_aspect_ratio() -> None:
    rgb = np.full((240, 320, 3), 200, np.uint8)
    x, sx, sy = preprocess(rgb, 512, "letterbox")
    assert tuple(x.shape) == (1, 512, 512, 3) and sx == sy == 320 / 512
    assert float(x[0, 500, 10, 0]) == 0.0 and float(x[0, 10, 10, 0]) == 200.0  # padding below the image
    _, sx, sy = preprocess(rgb, 512, "stretch")
    assert (sx, sy) == (320 / 512, 240 / 512)


@pytest.fixture(scope="module")
def detector() -> CenterNetDetector:
    threads = torch.get_num_threads()
    try:
        yield CenterNetDetector(threads=1)
    except UserError as exc:
        pytest.fail(str(exc))
    finally:
        torch.set_num_threads(threads)


def test_finds_the_toilet_and_the_tv_in_the_fixture_renders(detector: CenterNetDetector) -> None:
    fixtures = {f.name: f for f in load_fixtures()}
    for name, label in (("render_a", "toilet"), ("render_b", "tv")):
        det = detector.detect(FrameInput(fixtures[name].rgb))
        assert label in det.labels, (name, det.labels)
        assert (det.scores >= detector.threshold).all()


def test_nothing_on_a_blank_frame(detector: CenterNetDetector) -> None:
    assert len(detector.detect(FrameInput(np.zeros((120, 160, 3), np.uint8)))) == 0
