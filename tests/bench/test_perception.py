"""The perception benchmark: its scoring rules, and its JSON in the contract shape."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from bench.perception_set import CategoryScore, Truth, score
from stages.detect.base import Detections

pytestmark = pytest.mark.slow


def truth(box: list[float], coverage: float, category: str = "tv", instance: int = 1) -> Truth:
    return Truth(instance, category, np.array(box, np.float32), coverage)


def test_greedy_matching_and_the_ignore_rule_for_small_objects() -> None:
    gts = [truth([0, 0, 100, 100], 0.1), truth([200, 0, 210, 10], 0.001, instance=2)]
    dets = Detections(np.array([[0, 0, 100, 100], [2, 2, 98, 98], [200, 0, 210, 10], [300, 300, 350, 350],
                                [0, 0, 100, 100]], np.float32),
                      np.array([0.9, 0.8, 0.7, 0.6, 0.5]), ["tv", "tv", "tv", "tv", "chair"])
    s = CategoryScore()
    score(dets, gts, "tv", s)
    # the first tv hits the big one; its duplicate and the box far away are false positives; the
    # detection of the tiny tv counts neither way; the chair is another category's business
    assert (s.true_pos, s.false_pos, s.truths) == (1, 2, 1)
    assert s.recall == 1.0 and s.precision == 1 / 3
    # a detection overlapping an ignored object more than a counted one (IoU 0.92 vs 0.55) hits the counted one
    both = [truth([0, 0, 100, 100], 0.1), truth([0, 0, 100, 60], 0.01, instance=2)]
    near = CategoryScore()
    score(Detections(np.array([[0, 0, 100, 55]], np.float32), np.array([0.9]), ["tv"]), both, "tv", near)
    assert (near.true_pos, near.false_pos) == (1, 0)
    empty = CategoryScore()
    score(Detections(), gts, "tv", empty)
    assert empty.recall == 0.0 and np.isnan(empty.precision)


def test_quick_json_has_the_contract_shape() -> None:
    out = subprocess.run([sys.executable, "-m", "bench.perception", "--json", "--quick"], capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    doc = json.loads(out.stdout)
    assert doc["bench"] == "perception"
    by = {r["name"]: r for r in doc["results"] if r["name"] != "detector"}
    detector = [r for r in doc["results"] if r["name"] == "detector"]
    assert {r["threads"] for r in detector} == {1, 2} and all(r["p50_ms"] > 0 for r in detector)
    for c in ("couch", "bed", "toilet", "tv", "chair", "plant"):
        assert f"recall.{c}" in by and f"precision.{c}" in by
        v = by[f"recall.{c}"]["value"]
        assert v is None or 0.0 <= v <= 1.0
    assert 0.0 < by["mask_iou"]["value"] <= 1.0
    assert by["map_update"]["p50_ms"] > 0 and by["frontiers"]["p50_ms"] > 0
    assert by["runner_vs_tfjs"]["max_abs_err"] < 2.5e-3
