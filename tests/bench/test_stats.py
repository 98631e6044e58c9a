"""The benchmarks' shared statistics."""

from __future__ import annotations

import math

import pytest

from bench.stats import percentiles, wilson


@pytest.mark.parametrize(("hits", "n", "low", "high"), [
    (5, 10, 0.2366, 0.7634),  # textbook values of the Wilson score interval at 95%
    (0, 10, 0.0, 0.2775),
    (10, 10, 0.7225, 1.0),
    (13, 27, 0.3074, 0.6601),  # as scipy.stats.binomtest(13, 27).proportion_ci(method="wilson")
])
def test_wilson_interval(hits: int, n: int, low: float, high: float) -> None:
    lo, hi = wilson(hits, n)
    assert lo == pytest.approx(low, abs=1e-4) and hi == pytest.approx(high, abs=1e-4)


def test_no_objects_give_no_interval_and_no_samples_no_percentiles() -> None:
    assert all(math.isnan(v) for v in wilson(0, 0))
    assert all(math.isnan(v) for v in percentiles([]))
