"""The look (the CPU stand-in for the VLM looking at the crop) on real renders: the simulator's
frames stored as the detector's fixtures (tests/stages/detect/fixtures), boxes from the reference
runner's detections on the whole frame."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.errors import UserError
from stages.detect.centernet import RUNNER_NAMES, CenterNetDetector
from stages.planning.pictures import expand_box
from stages.verify.look import LOOK_EXPAND, LookConfig, Looker, aggregate, crop_box
from stages.verify.look import RUNNER_NAMES as LOOK_RUNNERS
from tools.reference_check import load_fixtures

# the reference runner's detections on the whole frame (threshold 0.1)
TOILET_SMALL = (140.0, 107.0, 176.0, 187.0)  # render_small (320 x 240): toilet 0.67
TV_B = (332.0, 267.0, 382.0, 347.0)  # render_b (512 x 512): tv 0.69
WALL_SMALL = (230.0, 10.0, 300.0, 70.0)  # render_small: bare wall, nothing detected there


def test_the_config_names_the_detectors_runners_and_refuses_others() -> None:
    assert LOOK_RUNNERS == RUNNER_NAMES
    with pytest.raises(ValueError, match="runner"):
        LookConfig(runner="fastest")
    assert LookConfig().expand == LOOK_EXPAND  # wider than the VLM picture's box: calibrated


def test_the_crop_is_the_vlm_pictures_box_grown_to_a_minimum_side() -> None:
    box = (100.0, 80.0, 180.0, 150.0)
    assert crop_box(box, 320, 240, 0.15, 1) == expand_box(box, 320, 240)
    x1, y1, x2, y2 = crop_box((10.0, 100.0, 14.0, 104.0), 320, 240, 0.15, 32)  # a tiny box near the left edge
    assert (x2 - x1 + 1, y2 - y1 + 1) == (32, 32) and x1 == 0  # grown, shifted inside the frame
    assert crop_box((0.0, 0.0, 10.0, 10.0), 20, 20, 0.15, 32) == (0, 0, 19, 19)  # never beyond the frame


def test_the_objects_score_aggregates_its_views() -> None:
    assert aggregate([0.1, 0.5, 0.3]) == 0.5
    assert aggregate([0.1, 0.5, 0.3], "mean") == pytest.approx(0.3)
    assert aggregate([]) == 0.0


@pytest.fixture(scope="module")
def looker() -> Looker:
    threads = torch.get_num_threads()
    try:
        yield Looker(LookConfig(), CenterNetDetector(threads=1))
    except UserError as exc:
        pytest.fail(str(exc))
    finally:
        torch.set_num_threads(threads)


def test_a_true_object_scores_higher_than_a_wall_or_another_object(looker: Looker) -> None:
    fx = {f.name: f.rgb for f in load_fixtures()}
    small, b = fx["render_small"], fx["render_b"]
    toilet = looker.score_view(small, TOILET_SMALL, "toilet")
    wall = looker.score_view(small, WALL_SMALL, "toilet")
    tv_as_toilet = looker.score_view(b, TV_B, "toilet")
    toilet_as_bed = looker.score_view(small, TOILET_SMALL, "bed")
    assert toilet > 0.3, toilet
    assert max(wall, tv_as_toilet, toilet_as_bed) < toilet / 3, (toilet, wall, tv_as_toilet, toilet_as_bed)


def test_the_objects_score_is_the_best_of_its_views_looks(looker: Looker, monkeypatch) -> None:
    seen = []
    monkeypatch.setattr(looker, "score_view", lambda rgb, box, label: seen.append((box, label)) or box[0] / 10)
    views = [(np.zeros((4, 4, 3), np.uint8), (k, 0.0, 1.0, 1.0)) for k in (1.0, 3.0, 2.0)]
    assert looker.score(views, "tv") == pytest.approx(0.3) and [b[0] for b, _ in seen] == [1.0, 3.0, 2.0]
    assert looker.score([], "tv") == 0.0


def test_a_label_outside_the_detectors_is_refused(looker: Looker) -> None:
    with pytest.raises(ValueError, match="not a CenterNet"):
        looker.score_view(np.zeros((240, 320, 3), np.uint8), TOILET_SMALL, "plant")


def test_a_detector_of_another_runner_is_refused(looker: Looker) -> None:
    with pytest.raises(ValueError, match="runs 'reference'"):
        Looker(LookConfig(runner="fast"), looker.detector)
