"""Small helpers shared by the benchmarks: percentiles, machine description, table printing."""

from __future__ import annotations

import os
import platform
from collections.abc import Sequence

import numpy as np

from pipeline.textable import table

__all__ = ["machine", "percentiles", "table"]


def percentiles(samples: Sequence[float], qs: Sequence[float] = (50, 99)) -> list[float]:
    """Percentiles of `samples` (NaN when there are none, so a missing figure never looks good)."""
    if len(samples) == 0:
        return [float("nan")] * len(qs)
    return [float(v) for v in np.percentile(np.asarray(samples, dtype=np.float64), qs)]


def machine() -> dict[str, object]:
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return {"cpus": os.cpu_count(), "cpu": cpu, "python": platform.python_version(),
            "kernel": platform.release()}
