"""The `semantic` stand-in: truth masks degraded by a seeded noise model."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import UserError
from stages.common.categories import CATEGORY_ID
from stages.detect.base import FrameInput
from stages.detect.configs import SemanticConfig
from stages.detect.semantic import SemanticDetector


def frame(size: int = 40, dist: float = 2.0) -> FrameInput:
    inst = np.zeros((120, 160), np.int32)
    cat = np.zeros((120, 160), np.int32)
    inst[20:20 + size, 30:30 + size] = 1
    cat[inst == 1] = CATEGORY_ID["couch"]
    inst[80:84, 100:104] = 2  # 16 px: under min_pixels
    cat[inst == 2] = CATEGORY_ID["tv"]
    depth = np.full((120, 160), dist, np.float32)
    return FrameInput(np.zeros((120, 160, 3), np.uint8), depth, inst, cat)


def test_without_noise_it_returns_the_truth() -> None:
    p = SemanticConfig(p_max=1.0, area50=1e-9, confusion=0.0, jitter=0.0, false_positives=0.0)
    out = SemanticDetector(p).detect(frame())
    assert out.labels == ["couch"]
    np.testing.assert_allclose(out.boxes[0], [30, 20, 70, 60])


def test_same_seed_same_noise_and_misses_grow_with_distance() -> None:
    a = [SemanticDetector(SemanticConfig(seed=3)).detect(frame()) for _ in range(2)]
    np.testing.assert_array_equal(a[0].boxes, a[1].boxes)
    near = SemanticDetector(SemanticConfig(seed=1, false_positives=0.0))
    far = SemanticDetector(SemanticConfig(seed=1, false_positives=0.0))
    hits_near = sum(len(near.detect(frame(dist=2.0))) for _ in range(200))
    hits_far = sum(len(far.detect(frame(dist=8.0))) for _ in range(200))
    assert hits_near > 150 and hits_far < 0.5 * hits_near


def test_needs_the_masks() -> None:
    with pytest.raises(UserError, match="needs the simulator's masks"):
        SemanticDetector().detect(FrameInput(np.zeros((4, 4, 3), np.uint8)))
