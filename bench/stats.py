"""Small helpers shared by the benchmarks: percentiles, intervals, machine description, table printing."""

from __future__ import annotations

import math
import os
import platform
from collections.abc import Sequence

import numpy as np

from pipeline.machine import cpu_extension, cpu_model
from pipeline.textable import table

__all__ = ["machine", "percentiles", "table", "wilson"]


def percentiles(samples: Sequence[float], qs: Sequence[float] = (50, 99)) -> list[float]:
    """Percentiles of `samples` (NaN when there are none, so a missing figure never looks good)."""
    if len(samples) == 0:
        return [float("nan")] * len(qs)
    return [float(v) for v in np.percentile(np.asarray(samples, dtype=np.float64), qs)]


def wilson(hits: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval (95% at the default z) of a proportion hits / n: sound at a few dozen
    objects and at 0 or n, where hits / n +- z standard errors is not. (NaN, NaN) when n is 0."""
    if n <= 0:
        return float("nan"), float("nan")
    p = hits / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def machine() -> dict[str, object]:
    return {"cpus": os.cpu_count(), "cpu": cpu_model(), "cpu_extension": cpu_extension(),
            "python": platform.python_version(), "kernel": platform.release()}
