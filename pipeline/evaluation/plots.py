"""The report's PNGs; each is written with the JSON it was drawn from beside it (same stem)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def _save(fig: Any, data: Any, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    path.with_suffix(".json").write_text(json.dumps(data, indent=1) + "\n")


def plot_time_breakdown(data: dict[str, dict[str, float | None]], path: Path) -> None:
    """Stacked bars: mean seconds per episode driving, turning, idle, per agent and mode; beside each, a
    narrow bar of the time the pose stood still (the paper's idle, which overlaps the three)."""
    labels = list(data)
    x = list(range(len(labels)))
    fig, ax = plt.subplots(figsize=(max(6, 1.4 * len(labels) + 3), 4))
    bottom = [0.0] * len(labels)
    for part, color in (("drive_s", "tab:green"), ("turn_s", "tab:orange"), ("idle_s", "tab:gray")):
        values = [data[k].get(part) or 0.0 for k in labels]
        ax.bar(x, values, width=0.6, bottom=bottom, label=part[:-2], color=color)
        bottom = [b + v for b, v in zip(bottom, values, strict=True)]
    still = [data[k].get("stationary_s") for k in labels]
    if any(v is not None for v in still):
        ax.bar([i + 0.4 for i, v in enumerate(still) if v is not None], [v for v in still if v is not None],
               width=0.15, color="black", label="stationary (the paper's idle)")
    ax.set_xticks(x, labels, rotation=20)
    ax.set_ylabel("seconds per episode (mean)")
    ax.set_title("time breakdown")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    _save(fig, data, path)


def plot_blind_gaps(data: dict[str, dict[str, Any]], path: Path) -> None:
    """The detector's blind-gap histogram per agent and mode, as fractions of its gaps."""
    fig, ax = plt.subplots(figsize=(10, 4))
    cells = [(k, h) for k, h in data.items() if h and sum(h["counts"])]
    if cells:
        edges = cells[0][1]["edges_ms"]
        labels = [f"{edges[i]:g}-{edges[i + 1]:g}" if edges[i + 1] != "inf" else f">{edges[i]:g}"
                  for i in range(len(edges) - 1)]
        width = 0.8 / len(cells)
        for k, (name, h) in enumerate(cells):
            total = sum(h["counts"])
            ax.bar([i + k * width for i in range(len(labels))], [c / total for c in h["counts"]], width, label=name)
        ax.set_xticks([i + 0.4 - width / 2 for i in range(len(labels))], labels, rotation=45)
        ax.legend()
    ax.set_xlabel("blind gap (ms between consecutive distinct frames the detector processed)")
    ax.set_ylabel("fraction of gaps")
    ax.set_title("detector blind gaps")
    _save(fig, data, path)


def plot_sr_budget(data: dict[str, Any], path: Path) -> None:
    """SR against the time budget: the episodes that succeeded within each budget."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, sr in data["sr"].items():
        if None not in sr:  # None: no episode finished
            ax.plot(data["budgets_s"], sr, label=name, linestyle="--" if name.endswith(" sync") else "-",
                    drawstyle="steps-post")
    ax.set_xlabel("time budget (s: sim time in sync, the clock's in real)")
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1)
    ax.set_title("SR against the time budget")
    if data["sr"]:
        ax.legend()
    _save(fig, data, path)


def plot_per_category(data: dict[str, dict[str, dict[str, float | int]]], path: Path) -> None:
    """SR per target category, one bar per agent and mode."""
    cells = list(data)
    cats = sorted({c for v in data.values() for c in v})
    fig, ax = plt.subplots(figsize=(max(6, 1.3 * len(cats) + 2), 4))
    width = 0.8 / max(1, len(cells))
    for k, name in enumerate(cells):
        ax.bar([i + k * width for i in range(len(cats))], [data[name].get(c, {}).get("sr", 0.0) for c in cats],
               width, label=name)
    ax.set_xticks([i + 0.4 - width / 2 for i in range(len(cats))], cats)
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1)
    ax.set_title("SR per category")
    if cells:
        ax.legend()
    _save(fig, data, path)


def plot_sweep(field: str, data: dict[str, Any], path: Path) -> None:
    """SR and SCT (rows) against the swept value, sync and real side by side (columns), one line
    per agent with its 95% interval; the values evenly spaced in their order (0, 300, 1000, 3000)."""
    modes = [m for m in ("sync", "real") if any(m in a for a in data["agents"].values())] or ["real"]
    values = data["values"]
    fig, axes = plt.subplots(2, len(modes), figsize=(5 * len(modes) + 1, 7), squeeze=False)
    for col, mode in enumerate(modes):
        for row, (key, title) in enumerate((("success_rate", "SR"), ("sct", "SCT"))):
            ax = axes[row][col]
            for agent, by_mode in data["agents"].items():
                pts = [(values.index(e["value"]), e[key]) for e in by_mode.get(mode, []) if e.get(key)
                       and e[key].get("value") is not None]
                if not pts:
                    continue
                xs = [x for x, _ in pts]
                ys = [f["value"] for _, f in pts]
                lo = [f["value"] - f["ci95"][0] if f["ci95"][0] is not None else 0.0 for _, f in pts]
                hi = [f["ci95"][1] - f["value"] if f["ci95"][1] is not None else 0.0 for _, f in pts]
                ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=3, label=agent)
            ax.set_xticks(range(len(values)), values)
            ax.set_ylim(0, 1)
            ax.set_xlabel(data["label"])
            ax.set_ylabel(title)
            ax.set_title(f"{title} against {data['label']}, {mode}")
            if ax.get_legend_handles_labels()[0]:
                ax.legend()
    fig.suptitle(field)
    _save(fig, data, path)
