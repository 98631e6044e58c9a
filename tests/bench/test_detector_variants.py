"""bench.detector_variants: the hardware probe, the FLOP count, interleaved timing and the TF.js errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bench.detector_variants import centernet_gflop, matmul_gflops, tfjs_errors, time_interleaved
from stages.detect.centernet import CenterNetDetector


@pytest.fixture(autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_probe_and_flop_count() -> None:
    assert matmul_gflops(torch.float32, n=256, reps=3) > 0
    assert 2.0 < centernet_gflop(512) < 3.5  # the issue counts ~2.6 GFLOP per 512x512 frame
    assert centernet_gflop(384) < centernet_gflop(512)


def test_interleaved_timing_and_errors_by_input_size() -> None:
    dets = {"reference": CenterNetDetector(), "fast-384": CenterNetDetector(runner="fast-384")}
    frames = [np.zeros((240, 320, 3), np.uint8)] * 2
    t = time_interleaved(dets, frames, 1)
    assert set(t) == set(dets) and all(len(v) == 2 and min(v) > 0 for v in t.values())
    assert all(v is None for v in tfjs_errors(dets["fast-384"]).values())  # TF.js ran at 512 only
    err = tfjs_errors(dets["reference"])
    assert err["row_box_err"] < 1e-3 and err["row_score_err"] < 1e-3 and err["missed"] == 0
