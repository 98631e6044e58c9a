"""table.json: the eval's figures with 95% intervals.

    agents.NAME.MODE       episodes, success_rate (Wilson), the means (bootstrap): spl, dtg, sct,
                           sct_turn_aware, detection_fps (detector frames / completion_s),
                           detections_per_action, idle_s, drive_s, turn_s, stationary_s, completion_s,
                           blind_gap_p95_ms; null for a mode the agent has not
    agents.NAME.real_minus_sync   sr_diff, spl_diff, dtg_diff on the episodes both modes finished
    pairs.A/B.MODE         A against B on the episodes both finished: sr_diff, spl_diff (A - B),
                           sct_ratio, detection_fps_ratio (A / B), paired bootstrap

Each figure is {value, ci95: [lo, hi], n}: n the episodes it is over (a row without the field, e.g.
no detection_fps when the detector saw fewer than two frames, is left out of that figure).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

from pipeline.evaluation.records import CellRecords
from pipeline.evaluation.statistics import RESAMPLES, Estimate, bootstrap_mean, paired_bootstrap, wilson

Row = dict[str, Any]


def _field(name: str) -> Callable[[Row], float | None]:
    def get(row: Row) -> float | None:
        v = row.get(name)
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None
    return get


def _per_action(row: Row) -> float | None:
    """Detector frames per discrete action: needs the sim's `actions` count in the episode row."""
    frames, actions = row.get("detector_frames"), row.get("actions")
    if isinstance(frames, (int, float)) and isinstance(actions, (int, float)) and actions > 0:
        return frames / actions
    return None


def _frames_per_second(row: Row) -> float | None:
    """Detector frames per second of the episode's own time (completion_s: sim time in sync, the clock's
    in real). Not the detect stage's `detection_fps`: that is over the frames' stamps, which are the
    wall clock's even in sync, where the world waits and an episode's seconds are sim seconds."""
    frames, t = row.get("detector_frames"), row.get("completion_s")
    if isinstance(frames, (int, float)) and isinstance(t, (int, float)) and t > 0:
        return frames / t
    return None


def _success(row: Row) -> float:
    return 1.0 if row.get("success") else 0.0


# table name -> how to read it from an episode row
MEANS: dict[str, Callable[[Row], float | None]] = {
    "spl": _field("spl"), "dtg": _field("dtg_m"), "sct": _field("sct"), "sct_turn_aware": _field("sct_turn_aware"),
    "detection_fps": _frames_per_second, "detections_per_action": _per_action,
    "idle_s": _field("idle_s"), "drive_s": _field("drive_s"), "turn_s": _field("turn_s"),
    "stationary_s": _field("stationary_s"),
    "completion_s": _field("completion_s"), "blind_gap_p95_ms": _field("detector_blind_gap_p95_ms"),
}
DIFFS = {"sr_diff": _success, "spl_diff": MEANS["spl"], "dtg_diff": MEANS["dtg"], "sct_diff": MEANS["sct"]}
RATIOS = {"sct_ratio": MEANS["sct"], "sct_turn_aware_ratio": MEANS["sct_turn_aware"],
          "detection_fps_ratio": MEANS["detection_fps"]}


def key_of(row: Row) -> tuple[str, str]:
    return str(row.get("scene_id")), str(row["episode_id"])


def cell_figures(rows: list[Row], seed: int, key: str) -> dict[str, Any]:
    out: dict[str, Any] = {"episodes": len(rows),
                           "success_rate": wilson(sum(bool(r.get("success")) for r in rows), len(rows)).to_json()}
    for name, get in MEANS.items():
        values = [v for r in rows if (v := get(r)) is not None]
        out[name] = bootstrap_mean(values, seed, f"{key}/{name}").to_json()
    return out


def paired(rows_a: list[Row], rows_b: list[Row], stats: dict[str, tuple[str, Callable[[Row], float | None]]],
           seed: int, key: str) -> dict[str, Any]:
    """Each stat (name -> (diff|ratio, getter)) over the episodes both lists finished."""
    b_by = {key_of(r): r for r in rows_b}
    common = [(a, b_by[key_of(a)]) for a in rows_a if key_of(a) in b_by]
    out: dict[str, Any] = {"episodes": len(common)}
    for name, (stat, get) in stats.items():
        pairs = [(x, y) for a, b in common if (x := get(a)) is not None and (y := get(b)) is not None]
        est = paired_bootstrap([p[0] for p in pairs], [p[1] for p in pairs], stat, seed, f"{key}/{name}") \
            if pairs else Estimate(None, None, None, 0)
        out[name] = est.to_json()
    return out


PAIR_STATS = {**{k: ("diff", g) for k, g in DIFFS.items() if k in ("sr_diff", "spl_diff")},
              **{k: ("ratio", g) for k, g in RATIOS.items()}}
MODE_STATS = {k: ("diff", g) for k, g in DIFFS.items()}


def build_table(cells: dict[str, dict[str, CellRecords | None]], seed: int,
                meta: dict[str, Any] | None = None) -> dict[str, Any]:
    agents: dict[str, Any] = {}
    for name, modes in cells.items():
        agents[name] = {m: None if c is None else cell_figures(c.rows, seed, f"{name}/{m}") for m, c in modes.items()}
        sync, real = modes.get("sync"), modes.get("real")
        if sync is not None and real is not None:
            agents[name]["real_minus_sync"] = paired(real.rows, sync.rows, MODE_STATS, seed, f"{name}/real-sync")
    pairs: dict[str, Any] = {}
    for a, b in itertools.combinations(cells, 2):
        by_mode = {}
        for m in cells[a]:
            ca, cb = cells[a].get(m), cells[b].get(m)
            if ca is not None and cb is not None:
                p = paired(ca.rows, cb.rows, PAIR_STATS, seed, f"{a}/{b}/{m}")
                if p["episodes"]:  # no episode in common: nothing to compare
                    by_mode[m] = p
        if by_mode:
            pairs[f"{a}/{b}"] = by_mode
    return {**(meta or {}), "seed": seed, "confidence": 0.95, "bootstrap_resamples": RESAMPLES,
            "agents": agents, "pairs": pairs}
