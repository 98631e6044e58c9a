"""The centernet backend: pre/post-processing around the graph, and detections on a real render."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.errors import UserError
from stages.detect.base import Detections, FrameInput, box_iou
from stages.detect.centernet import (
    COCO_LABELS,
    QUERY_THRESHOLDS,
    CenterNetDetector,
    Heads,
    merge_readouts,
    peaks,
    postprocess,
    preprocess,
    query_readout,
    query_thresholds,
)
from tools.reference_check import load_fixtures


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


def heads_with(blobs: list[tuple[str, int, int, float]], wh: float = 20.0) -> Heads:
    """A hand-made heatmap: (label, row, col, peak) blobs falling off by half per cell; `wh` everywhere."""
    heat = np.zeros((128, 128, 80), np.float32)
    for label, r, c, v in blobs:
        ch = COCO_LABELS.index(label)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                heat[r + dr, c + dc, ch] = max(heat[r + dr, c + dc, ch], v * (0.5 if dr or dc else 1.0))
    return Heads(np.zeros((100, 6), np.float32), heat, np.full((128, 128, 4), wh, np.float32), 320, 240,
                 320 / 512, 320 / 512)


def test_peaks_are_the_max_pool_equality_a_plateau_keeps_all_its_cells() -> None:
    heat = np.zeros((6, 6), np.float32)
    heat[1, 1], heat[1, 2] = 0.5, 0.5  # a plateau
    heat[4, 4], heat[4, 3] = 0.3, 0.2
    assert set(zip(*np.nonzero(peaks(heat) & (heat > 0)), strict=True)) == {(1, 1), (1, 2), (4, 4)}


def test_query_readout_on_a_hand_made_heatmap() -> None:
    heads = heads_with([("couch", 40, 60, 0.2), ("couch", 80, 20, 0.05), ("couch", 120, 60, 0.9),
                        ("bench", 40, 62, 0.6)])
    det = query_readout(heads, query_thresholds(["couch", "not a coco label"]))
    # the 0.2 peak only: the 0.05 one is under the default threshold, the 0.9 one is in the letterbox
    # padding (row 120 -> image row 300 of 240), the bench channel was not asked for
    assert det.labels == ["couch"]
    np.testing.assert_allclose(det.scores, [0.2])
    np.testing.assert_allclose(det.boxes[0], np.array([240 - 20, 160 - 20, 240 + 20, 160 + 20]) * 320 / 512)
    low = query_readout(heads, {COCO_LABELS.index("couch"): 0.04})
    assert len(low) == 2 and low.scores[0] == pytest.approx(0.2)
    assert len(query_readout(heads, {COCO_LABELS.index("couch"): 0.3})) == 0


def test_query_thresholds_follow_the_runner() -> None:
    couch = COCO_LABELS.index("couch")
    assert query_thresholds(["couch"], "bf16-320")[couch] == QUERY_THRESHOLDS["bf16-320"]["couch"]
    # a runner not tuned for takes the reference's
    assert query_thresholds(["couch"], "fast")[couch] == QUERY_THRESHOLDS["reference"]["couch"]
    assert query_thresholds(["couch"], "bf16-320") != query_thresholds(["couch"])


def test_query_detections_replace_the_top_k_ones_of_their_label() -> None:
    topk = Detections(np.array([[0, 0, 10, 10], [20, 20, 40, 40]], np.float32), np.array([0.6, 0.3]),
                      ["bench", "couch"])
    query = Detections(np.array([[20, 20, 41, 41], [100, 100, 150, 150]], np.float32), np.array([0.3, 0.12]),
                       ["couch", "couch"])
    both = merge_readouts(topk, query, {"couch"})
    assert both.labels == ["bench", "couch", "couch"] and both.scores.tolist() == pytest.approx([0.6, 0.3, 0.12])


def test_query_readout_on_the_fixture_renders(detector: CenterNetDetector) -> None:
    fixtures = {f.name: f for f in load_fixtures()}
    try:
        for name, label in (("render_a", "toilet"), ("render_b", "tv")):
            frame = FrameInput(fixtures[name].rgb)
            detector.set_queries([])
            plain = detector.detect(frame)
            detector.set_queries([label])
            queried = detector.detect(frame)
            heads = detector.heads(frame)
            # the graph's own top-k rows are the heatmap's peaks: the query readout finds the same box
            mine = plain.of({label})
            ours = queried.of({label})
            assert len(ours) >= len(mine) >= 1
            assert box_iou(mine.boxes[:1], ours.boxes).max() > 0.99
            assert set(queried.labels) - {label} == set(plain.labels) - {label}
            row = heads.raw[np.argmax(heads.raw[:, 5] == COCO_LABELS.index(label))]
            assert heads.keypoints[..., COCO_LABELS.index(label)].max() == pytest.approx(float(row[4]), abs=1e-6)
    finally:
        detector.set_queries([])
