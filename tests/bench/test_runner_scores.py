"""bench.runner_scores: pairing detections across runners and reading the verifier's thresholds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.perception import CATEGORIES
from bench.runner_scores import main, pairs, verifier_thresholds
from stages.detect.base import Detections

ROOT = Path(__file__).resolve().parents[2]


def dets(boxes: list[list[float]], scores: list[float]) -> Detections:
    return Detections(np.array(boxes, np.float32).reshape(-1, 4), np.array(scores, np.float32), ["chair"] * len(scores))


def test_pairs_overlapping_detections_once_best_first() -> None:
    a = dets([[0, 0, 10, 10], [50, 50, 60, 60], [0, 0, 10, 11]], [0.5, 0.4, 0.3])
    b = dets([[0, 0, 10, 10], [100, 100, 110, 110]], [0.45, 0.9])
    assert pairs(a, b) == [(0.5, pytest.approx(0.45))]  # the second box has no partner; b's first is taken
    assert pairs(a, dets([], [])) == []


def test_the_shipped_graph_has_a_threshold_per_category() -> None:
    got = verifier_thresholds(ROOT / "profiles" / "rtnav.yaml")
    assert set(got) == set(CATEGORIES) and got["chair"] == 0.5 and got["bed"] == 0.401  # bed: min_score


def test_a_graph_that_extends_another_reads_the_merged_verifier() -> None:
    got = verifier_thresholds(ROOT / "profiles" / "rtnav-ros2.yaml")  # extends rtnav.yaml
    assert got == verifier_thresholds(ROOT / "profiles" / "rtnav.yaml")


def test_a_graph_without_the_detector_verifier_is_a_one_line_error(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    g = tmp_path / "g.yaml"
    g.write_text("stages: {planner: {params: {policy: {verifier: {name: vlm}}}}}\n")
    assert main(["--graph", str(g)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "verifier.name is 'vlm'" in err and str(g) in err
