"""A top-down picture per episode, drawn from a run folder's files only: `RUN/episodes/ID.png`
(written by `pipeline run` at its end) and, gathered from an eval's runs, `DIR/NAME/MODE/episodes/ID.png`.

What it draws, and from which file:
- the agent's map (obstacles, explored) and the path it drove, start to stop: `maps/INDEX.npz`,
  written by the mapper at each episode's end (`stages.mapping.episode_map`);
- the target objects and the success radius around them, the outcome: the episode's row
  (`episodes.jsonl`, or the stages' `records/episodes/*.jsonl` of a run cut short): `goal_objects`,
  `goal_radius_m`, `success`, `end_reason`;
- the frontiers the planner chose, in order, and the objects it accepted: `decisions.jsonl`
  (`kind` `frontier` with `frontier: [x, z]`, `accept` with `point: [x, z]`), by episode index.

An episode without a map file (a graph without the mapper) still gets its targets, frontiers and
outcome. ID is the episode id with anything but letters, digits, '.', '_' and '-' replaced by '_'.
"""

from __future__ import annotations

import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from pipeline.evaluation.records import SUPERSEDED, read_jsonl, read_rows, units

SIZE_IN, DPI = 6.0, 100  # every picture 600 x 600 px
FOLDER = "episodes"


@dataclass
class EpisodeMap:
    obstacles: np.ndarray
    explored: np.ndarray
    extent: tuple[float, float, float, float]  # x0, x1, z0, z1
    path: np.ndarray  # N x 3: x, z, yaw
    index: int
    episode: str


@dataclass
class EpisodeFiles:
    """What a run folder holds of one episode."""

    row: dict[str, Any]
    index: int | None = None
    map: EpisodeMap | None = None
    decisions: list[dict[str, Any]] = field(default_factory=list)


def picture_name(episode_id: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", episode_id) + ".png"


def read_map(path: Path) -> EpisodeMap:
    with np.load(path) as z:
        return EpisodeMap(z["obstacles"].astype(bool), z["explored"].astype(bool),
                          tuple(float(v) for v in z["extent"]), np.asarray(z["path"], np.float64).reshape(-1, 3),
                          int(z["index"]), str(z["episode"]))


def read_episodes(run_dir: Path) -> list[EpisodeFiles]:
    """Every finished episode of the run with its map and the planner's decisions."""
    maps: dict[str, EpisodeMap] = {}
    for p in sorted((run_dir / "maps").glob("*.npz")):
        try:
            m = read_map(p)
        except (OSError, ValueError, KeyError):
            continue  # a file cut short by a killed mapper
        maps[m.episode] = m
    keys: dict[str, int] = {}  # episode id -> index, from the stages' records (their key is the index)
    for p in sorted((run_dir / "records" / "episodes").glob("*.jsonl")):
        for r in read_jsonl(p):
            if isinstance(r.get("key"), int) and "episode_id" in r:
                keys.setdefault(str(r["episode_id"]), r["key"])
    decisions: dict[int, list[dict[str, Any]]] = {}
    for d in read_jsonl(run_dir / "decisions.jsonl"):
        if isinstance(d.get("index"), int):
            decisions.setdefault(d["index"], []).append(d)
    out = []
    for row in read_rows(run_dir):
        eid = str(row["episode_id"])
        m = maps.get(eid)
        index = m.index if m is not None else keys.get(eid)
        out.append(EpisodeFiles(row, index, m, decisions.get(index, []) if index is not None else []))
    return out


def _point(v: Any) -> tuple[float, float] | None:
    if isinstance(v, (list, tuple)) and len(v) >= 2 and all(isinstance(x, (int, float)) for x in v[:2]):
        return float(v[0]), float(v[1])
    return None


def draw_episode(ep: EpisodeFiles, path: Path) -> Path:
    """One episode's top-down picture (world x to the right, z up), SIZE_IN x SIZE_IN in at DPI."""
    row = ep.row
    fig = plt.figure(figsize=(SIZE_IN, SIZE_IN), dpi=DPI)
    ax = fig.add_axes((0.1, 0.08, 0.85, 0.8))
    xs: list[float] = []
    zs: list[float] = []
    if ep.map is not None:
        m = ep.map
        img = np.ones((*m.explored.shape, 3))  # unknown: white
        img[m.explored] = (0.80, 0.90, 1.00)  # explored: light blue
        img[m.obstacles] = (0.15, 0.15, 0.15)  # obstacles: dark
        ax.imshow(img, origin="lower", extent=m.extent, interpolation="nearest")
        xs += [m.extent[0], m.extent[1]]
        zs += [m.extent[2], m.extent[3]]
        if len(m.path):
            ax.plot(m.path[:, 0], m.path[:, 1], color="tab:blue", linewidth=1.5, label="path driven")
            ax.plot(*m.path[0, :2], marker="o", color="tab:blue", markersize=7, linestyle="none", label="start")
            stop_color = "tab:green" if row.get("success") else "tab:red"
            ax.plot(*m.path[-1, :2], marker="X", color=stop_color, markersize=11, linestyle="none",
                    markeredgecolor="black", label="stop")
    radius = row.get("goal_radius_m")
    for i, g in enumerate(row.get("goal_objects") or []):
        p = _point(g)
        if p is None:
            continue
        ax.plot(*p, marker="*", color="gold", markeredgecolor="black", markersize=15, linestyle="none",
                label="target, success radius" if i == 0 else None)
        r = float(radius) if isinstance(radius, (int, float)) and radius > 0 else 0.0
        if r:
            ax.add_patch(plt.Circle(p, r, fill=False, linestyle="--", color="goldenrod"))
        xs += [p[0] - r, p[0] + r]
        zs += [p[1] - r, p[1] + r]
    fronts = [p for d in ep.decisions if d.get("kind") == "frontier" and (p := _point(d.get("frontier")))]
    for k, p in enumerate(fronts):
        ax.plot(*p, marker="D", color="tab:orange", markeredgecolor="black", markersize=6, linestyle="none",
                label="frontiers chosen (in order)" if k == 0 else None)
        ax.annotate(str(k + 1), p, textcoords="offset points", xytext=(4, 4), fontsize=7)
    accepted = [p for d in ep.decisions if d.get("kind") == "accept" and (p := _point(d.get("point")))]
    for k, p in enumerate(accepted):
        ax.plot(*p, marker="P", color="tab:purple", markeredgecolor="black", markersize=9, linestyle="none",
                label="object accepted" if k == 0 else None)
    if xs and zs:  # a square window around everything drawn: one metre is as long either way
        half = max(max(xs) - min(xs), max(zs) - min(zs)) / 2 + 0.5
        cx, cz = (max(xs) + min(xs)) / 2, (max(zs) + min(zs)) / 2
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cz - half, cz + half)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    outcome = "success" if row.get("success") else "failure"
    spl = row.get("spl")
    ax.set_title(f"{row.get('episode_id')} ({row.get('scene_id')}): find {row.get('object_category')}\n"
                 f"{outcome}, {row.get('end_reason') or '?'}"
                 + (f", SPL {spl:.2f}" if isinstance(spl, (int, float)) else "")
                 + (f", {row['completion_s']:.1f} s" if isinstance(row.get("completion_s"), (int, float)) else ""),
                 fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def write_episode_pictures(run_dir: Path) -> list[Path]:
    """RUN/episodes/ID.png for every finished episode of the run."""
    return [draw_episode(ep, run_dir / FOLDER / picture_name(str(ep.row["episode_id"]))) for ep in
            read_episodes(run_dir)]


def run_pictures(run_dir: Path) -> None:
    """`pipeline run`'s call at its end: the pictures, or one line saying why not (never fails the run)."""
    try:
        paths = write_episode_pictures(run_dir)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"warning: episode pictures of {run_dir}: {exc}")
        return
    if paths:
        print(f"episode pictures: {run_dir / FOLDER}/ ({len(paths)})")


def gather_pictures(cell_folder: Path) -> int:
    """DIR/NAME/MODE/episodes/ID.png for every episode the cell's table counts (the first run's row of an
    episode recorded twice): copied from its run, drawn from the run's files where the run has none
    (one interrupted before its end). Returns how many."""
    seen: set[str] = set()
    n = 0
    for u in units(cell_folder):
        run_dir = cell_folder / u.name
        todo = [str(r["episode_id"]) for r in u.rows if str(r["episode_id"]) not in seen]
        if not todo:
            continue
        seen.update(todo)
        missing = [e for e in todo if not (run_dir / FOLDER / picture_name(e)).exists()]
        drawn = {str(ep.row["episode_id"]): ep for ep in read_episodes(run_dir)} if missing else {}
        for e in todo:
            src, dest = run_dir / FOLDER / picture_name(e), cell_folder / FOLDER / picture_name(e)
            dest.parent.mkdir(exist_ok=True)
            if src.exists():
                shutil.copyfile(src, dest)
            elif e in drawn:
                draw_episode(drawn[e], dest)
            else:
                continue
            n += 1
    return n


def cell_folders(out: Path) -> list[Path]:
    """Every cell folder (OUT/NAME/MODE) of an eval folder."""
    return [m for a in sorted(out.iterdir()) if a.is_dir() for m in sorted(a.iterdir())
            if m.is_dir() and m.name != SUPERSEDED and m.name != FOLDER and any(m.glob("*.json"))]
