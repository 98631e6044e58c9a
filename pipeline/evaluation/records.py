"""The per-episode rows an eval reads back out of its run folders.

A cell's folder (OUT/NAME/MODE) holds one entry per run: `UNIT/` (an ordinary run folder),
`UNIT.json` (the marker: the cell's agent, mode, clock, graph hash, seed, episode file, the
episodes planned and the run's state) and `UNIT.log` (what `pipeline run` printed). An episode is
finished when its row has the sim's `success`: from `episodes.jsonl` once the run ended, or joined
here from the stages' `records/episodes/*.jsonl` while it runs or after it was interrupted (every
row a stage wrote up to then), so an interrupted run keeps its finished episodes.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

SUPERSEDED = "superseded"  # where a rerun moves runs of another graph hash or seed
DETECTOR_IMPL = ":DetectStage"  # the profile's stage whose blind gaps are the agent's detection gaps


def read_jsonl(path: Path) -> Iterator[dict[str, Any]]:
    try:
        text = path.read_text()
    except OSError:
        return
    for line in text.splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut short by a killed stage
        if isinstance(row, dict):
            yield row


def read_json_or_none(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def read_rows(run_dir: Path) -> list[dict[str, Any]]:
    """The run's finished episodes (rows with `success`), in the run's order."""
    merged = run_dir / "episodes.jsonl"
    if merged.exists():
        rows = list(read_jsonl(merged))
    else:
        by_key: dict[Any, dict[str, Any]] = {}
        for path in sorted((run_dir / "records" / "episodes").glob("*.jsonl")):
            for row in read_jsonl(path):
                by_key.setdefault(row.pop("key", None), {}).update(row)
        rows = [by_key[k] for k in sorted(by_key, key=lambda k: (isinstance(k, str), k))]
    return [r for r in rows if "success" in r and "episode_id" in r]


def detector_gaps(run_dir: Path) -> dict[str, Any] | None:
    """The blind-gap histogram of the run's detector stage (profile.json), None without one."""
    profile = read_json_or_none(run_dir / "profile.json")
    stages = profile.get("stages", {}) if isinstance(profile, dict) else {}
    for name, p in sorted(stages.items(), key=lambda kv: (not str(kv[1].get("impl", "")).endswith(DETECTOR_IMPL),
                                                          kv[0] != "detector")):
        if str(p.get("impl", "")).endswith(DETECTOR_IMPL) or name == "detector":
            return {"stage": name, **p["blind_gap_hist"]}
    return None


@dataclass
class Unit:
    """One run of a cell as found on disk."""

    name: str
    marker: dict[str, Any]
    rows: list[dict[str, Any]]
    gaps: dict[str, Any] | None


@dataclass
class CellRecords:
    """Every finished episode of one agent in one mode, each once."""

    agent: str
    mode: str
    rows: list[dict[str, Any]] = field(default_factory=list)
    gap_hist: dict[str, Any] | None = None  # summed over the runs
    markers: list[dict[str, Any]] = field(default_factory=list)
    duplicates: int = 0
    outside: int = 0  # finished episodes in the folder outside the latest eval's window: left out

    @property
    def hashes(self) -> list[str]:
        return sorted({str(m.get("graph_hash")) for m in self.markers})


def units(folder: Path) -> list[Unit]:
    """The runs under a cell's folder (markers in name order), with their finished rows."""
    out = []
    for marker_path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        marker = read_json_or_none(marker_path)
        if not isinstance(marker, dict) or "graph_hash" not in marker:
            continue
        run_dir = folder / marker_path.stem
        out.append(Unit(marker_path.stem, marker, read_rows(run_dir), detector_gaps(run_dir)))
    return out


def read_cell(folder: Path, agent: str, mode: str, window: set[tuple[str, str]] | None = None) -> CellRecords:
    """The cell's finished episodes; with `window` (the episodes the latest eval into the folder asked
    for) only those: a run whose episodes are all outside it is left out whole, its blind gaps too."""
    cell = CellRecords(agent, mode)
    seen: set[tuple[str, str]] = set()
    for u in units(folder):
        keys = [(str(row.get("scene_id")), str(row["episode_id"])) for row in u.rows]
        if window is not None and keys and not any(k in window for k in keys):
            cell.outside += len(keys)
            continue
        cell.markers.append(u.marker)
        for row, key in zip(u.rows, keys, strict=True):
            if window is not None and key not in window:
                cell.outside += 1
                continue
            if key in seen:
                cell.duplicates += 1
                continue
            seen.add(key)
            cell.rows.append({**row, "run": u.name})
        if u.gaps is not None:
            if cell.gap_hist is None:
                cell.gap_hist = {"edges_ms": u.gaps["edges_ms"], "counts": list(u.gaps["counts"])}
            elif cell.gap_hist["edges_ms"] == u.gaps["edges_ms"]:
                cell.gap_hist["counts"] = [a + b for a, b in zip(cell.gap_hist["counts"], u.gaps["counts"],
                                                                 strict=True)]
    return cell


def _window(keys: Any) -> set[tuple[str, str]] | None:
    return {(str(s), str(e)) for s, e in keys} if isinstance(keys, list) else None


def read_eval(out: Path) -> dict[str, dict[str, CellRecords | None]]:
    """Every agent and mode of an eval folder: {agent: {mode: records}}; a mode the agent does not
    have (`eval.json` declares it real-only) is None."""
    meta = read_json_or_none(out / "eval.json") or {}
    declared = meta.get("agents", {}) if isinstance(meta, dict) else {}
    modes_all = meta.get("modes", []) if isinstance(meta, dict) else []
    result: dict[str, dict[str, CellRecords | None]] = {}
    names = list(declared) + sorted(p.name for p in out.iterdir() if p.is_dir() and p.name not in declared)
    for name in names:
        folder = out / name
        if not folder.is_dir():
            continue
        found = sorted(p.name for p in folder.iterdir() if p.is_dir() and p.name != SUPERSEDED)
        modes = list(dict.fromkeys([*modes_all, *found]))
        if not any((folder / m).glob("*.json") for m in found):
            continue  # not a cell folder
        own = declared.get(name, {}).get("modes") or found
        windows = declared.get(name, {}).get("episodes") or {}  # absent in folders of older evals: every run
        result[name] = {m: read_cell(folder / m, name, m, _window(windows.get(m))) if m in own else None
                        for m in modes}
    return result
