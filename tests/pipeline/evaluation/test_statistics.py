"""The intervals on hand-made numbers: Wilson's known values, bootstrap coverage, the paired bootstrap."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.evaluation.statistics import bootstrap_mean, paired_bootstrap, wilson


def test_wilson_known_values() -> None:
    # the textbook values (z = 1.96): 0/10 -> 0-0.278, 5/10 -> 0.237-0.763, 10/10 -> 0.722-1
    for k, lo, hi in ((0, 0.0, 0.2775), (5, 0.2366, 0.7634), (10, 0.7225, 1.0)):
        e = wilson(k, 10)
        assert e.value == k / 10 and e.lo == pytest.approx(lo, abs=1e-4) and e.hi == pytest.approx(hi, abs=1e-4)
    assert wilson(0, 0).value is None
    # 30 episodes at 0.5: the "about +-17 points"
    e = wilson(15, 30)
    assert 0.16 < (e.hi - e.lo) / 2 < 0.18


def test_bootstrap_mean_interval() -> None:
    flat = bootstrap_mean([2.0] * 8, seed=0, key="k")
    assert (flat.value, flat.lo, flat.hi) == (2.0, 2.0, 2.0)
    e = bootstrap_mean(list(range(100)), seed=0, key="k")
    assert e.value == 49.5 and e.lo < 49.5 < e.hi
    assert 9 < e.hi - e.lo < 14  # 2 * 1.96 * 28.9 / 10 = 11.3
    assert bootstrap_mean(list(range(100)), seed=0, key="k") == e  # seeded
    assert bootstrap_mean(list(range(100)), seed=1, key="k") != e
    assert bootstrap_mean([], seed=0, key="k").value is None


def test_bootstrap_covers_the_true_mean() -> None:
    rng = np.random.default_rng(7)
    trials = 200
    hits = 0
    for t in range(trials):
        x = rng.exponential(1.0, 40)  # skewed, like completion times; the true mean is 1
        e = bootstrap_mean(x, seed=t, key="c", resamples=1000)
        hits += e.lo <= 1.0 <= e.hi
    assert 0.88 <= hits / trials <= 0.99, hits / trials


def test_paired_bootstrap_cancels_what_episodes_share() -> None:
    rng = np.random.default_rng(3)
    b = rng.uniform(0, 1, 30)  # episodes differ a lot
    a = b + 0.1  # but A beats B by 0.1 on every one
    d = paired_bootstrap(a, b, "diff", seed=0, key="d")
    assert d.value == pytest.approx(0.1) and d.lo == pytest.approx(0.1) and d.hi == pytest.approx(0.1)
    unpaired = bootstrap_mean(a, 0, "a").hi - bootstrap_mean(a, 0, "a").lo
    assert unpaired > 0.1  # each mean alone is far less certain than their paired difference
    r = paired_bootstrap(2 * b, b, "ratio", seed=0, key="r")
    assert r.value == pytest.approx(2.0) and r.lo == pytest.approx(2.0) and r.hi == pytest.approx(2.0)
    noisy = paired_bootstrap(b * rng.uniform(1.2, 2.0, 30), b, "ratio", seed=0, key="r")
    assert 1.2 < noisy.lo < noisy.value < noisy.hi < 2.0


def test_paired_bootstrap_edges() -> None:
    zero = paired_bootstrap([0.5, 0.2], [0.0, 0.0], "ratio", seed=0, key="z")
    assert zero.value is None and zero.lo is None and zero.n == 2
    with pytest.raises(ValueError):
        paired_bootstrap([1.0], [1.0, 2.0], "diff", seed=0, key="x")
    # a ratio over episodes where B succeeded once: resamples without it are left out, not inf
    some = paired_bootstrap([0.4, 0.0, 0.0, 0.6], [0.2, 0.0, 0.0, 0.0], "ratio", seed=0, key="s")
    assert some.value == pytest.approx(5.0) and some.hi is not None and np.isfinite(some.hi)
