"""Small helpers shared by the benchmarks: percentiles, machine description, table printing."""

from __future__ import annotations

import os
import platform
from collections.abc import Sequence

import numpy as np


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


def table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    """Plain-text table; `columns` are (key, heading, format spec)."""
    cells = [[h for _, h, _ in columns]]
    for r in rows:
        cells.append([("-" if r.get(k) is None else format(r[k], f)) for k, _, f in columns])
    widths = [max(len(c[i]) for c in cells) for i in range(len(columns))]
    lines = ["  ".join(c[i].rjust(widths[i]) if i else c[i].ljust(widths[i]) for i in range(len(columns)))
             for c in cells]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines)
