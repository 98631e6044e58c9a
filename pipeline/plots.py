"""PNG plots of a run folder: a timeline of the stages' steps and the blind-gap histograms."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def plot_timeline(trace: dict[str, Any], path: Path, window_s: float = 2.0) -> None:
    """The last `window_s` seconds of steps, one row per stage, budget misses in red."""
    names = {e["tid"]: e["args"]["name"] for e in trace["traceEvents"] if e.get("name") == "thread_name"}
    steps = [e for e in trace["traceEvents"] if e.get("ph") == "X"]
    fig, ax = plt.subplots(figsize=(12, 0.5 + 0.45 * max(1, len(names))))
    if steps:
        end = max(e["ts"] + e["dur"] for e in steps)
        start = end - window_s * 1e6
        for e in steps:
            if e["ts"] + e["dur"] < start:
                continue
            color = "tab:red" if e["args"].get("budget_miss") else "tab:blue"
            ax.broken_barh([((e["ts"] - start) / 1e3, max(e["dur"] / 1e3, 0.2))], (e["tid"] - 0.4, 0.8),
                           color=color)
    ax.set_yticks(list(names), [names[t] for t in names])
    ax.invert_yaxis()
    ax.set_xlabel(f"ms (last {window_s:g} s of the run; red: over budget)")
    ax.set_title("stage timeline")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_blind_gaps(profile: dict[str, Any], path: Path) -> None:
    stages = [(n, p) for n, p in profile["stages"].items() if sum(p["blind_gap_hist"]["counts"])]
    fig, ax = plt.subplots(figsize=(10, 4))
    if stages:
        edges = stages[0][1]["blind_gap_hist"]["edges_ms"]
        labels = [f"{edges[i]:g}-{edges[i + 1]:g}" if edges[i + 1] != "inf" else f">{edges[i]:g}"
                  for i in range(len(edges) - 1)]
        width = 0.8 / len(stages)
        for k, (name, p) in enumerate(stages):
            ax.bar([i + k * width for i in range(len(labels))], p["blind_gap_hist"]["counts"], width,
                   label=name)
        ax.set_xticks([i + 0.4 - width / 2 for i in range(len(labels))], labels, rotation=45)
        ax.legend()
    ax.set_xlabel("blind gap (ms between consecutive distinct input frames)")
    ax.set_ylabel("count")
    ax.set_title("blind gaps")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
