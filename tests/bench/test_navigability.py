"""The navigability benchmark runs and its figures mean what they say."""

from __future__ import annotations

import pytest

from bench.navigability import band_precision

pytestmark = pytest.mark.slow


def test_a_lower_band_marks_less_that_the_sim_blocks() -> None:
    vlfm, ours = band_precision(11, 0.61), band_precision(11, 0.15)
    assert ours["precision"] > vlfm["precision"] and ours["recall"] >= 0.99
    assert vlfm["blocked_share"] == pytest.approx(1 - vlfm["precision"])
