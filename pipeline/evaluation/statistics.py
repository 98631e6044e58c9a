"""95% intervals for the evaluation's figures: Wilson for a success rate, the percentile bootstrap
for a mean, the paired bootstrap for a difference or a ratio between two agents (or two modes) on the
same episodes. Every bootstrap is seeded, so a table is the same from the same records."""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

Z95 = 1.959963984540054
RESAMPLES = 2000


@dataclass(frozen=True)
class Estimate:
    value: float | None
    lo: float | None
    hi: float | None
    n: int

    def to_json(self) -> dict:
        return {"value": _r(self.value), "ci95": [_r(self.lo), _r(self.hi)], "n": self.n}


def _r(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else round(v, 6)


NONE = Estimate(None, None, None, 0)


def rng_for(seed: int, key: str) -> np.random.Generator:
    """A generator per (seed, figure): a figure's interval does not depend on what was computed before."""
    return np.random.default_rng([seed, zlib.crc32(key.encode())])


def wilson(successes: int, n: int, z: float = Z95) -> Estimate:
    """The Wilson score interval of a proportion (sound at 0 and n, unlike the normal one)."""
    if n == 0:
        return NONE
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return Estimate(p, max(0.0, centre - half), min(1.0, centre + half), n)


def bootstrap_mean(values: Sequence[float], seed: int, key: str, resamples: int = RESAMPLES) -> Estimate:
    """The mean and its percentile-bootstrap 95% interval."""
    x = np.asarray(values, np.float64)
    if x.size == 0:
        return NONE
    idx = rng_for(seed, key).integers(0, x.size, (resamples, x.size))
    means = x[idx].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return Estimate(float(x.mean()), float(lo), float(hi), int(x.size))


def _mean_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a.mean(axis=-1) - b.mean(axis=-1)


def _mean_ratio(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return a.mean(axis=-1) / b.mean(axis=-1)


STATS: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {"diff": _mean_diff, "ratio": _mean_ratio}


def paired_bootstrap(a: Sequence[float], b: Sequence[float], stat: str, seed: int, key: str,
                     resamples: int = RESAMPLES) -> Estimate:
    """mean(a) - mean(b) (`diff`) or mean(a) / mean(b) (`ratio`), a[i] and b[i] measured on the same
    episode: the episodes are resampled together, so what the episodes share cancels. A resample
    whose ratio has a zero denominator is left out of the interval (a ratio of zero means is None)."""
    x, y = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if x.shape != y.shape:
        raise ValueError(f"paired samples differ in length: {x.size} and {y.size}")
    if x.size == 0:
        return NONE
    fn = STATS[stat]
    value = float(fn(x, y))
    idx = rng_for(seed, key).integers(0, x.size, (resamples, x.size))
    draws = fn(x[idx], y[idx])
    draws = draws[np.isfinite(draws)]
    if draws.size == 0 or not math.isfinite(value):
        return Estimate(value if math.isfinite(value) else None, None, None, int(x.size))
    lo, hi = np.percentile(draws, [2.5, 97.5])
    return Estimate(value, float(lo), float(hi), int(x.size))
