"""Calibrating the planner's acceptance threshold on runs of episodes not reported (`val`).

    python -m pipeline run profiles/rtnav.yaml --episodes data/objectnav/val/val.json.gz --limit 20 --out runs/calib
    python -m tools.calibrate runs/calib [more runs]

Each verification the planner folded (`accept` or `reject` in decisions.jsonl, with its p_yes and
the candidate's point) is labelled by the episode's true goal objects (`goal_objects` in
episodes.jsonl): a candidate within the goal radius of one is the target. It prints, per
threshold, how many true and false verifications and objects would be accepted (an object is
accepted once any of its verifications is: the planner asks again with more evidence), the lowest
threshold whose acceptances are at least `--precision` right, and the highest that still accepts
every true object.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from pipeline.errors import UserError
from pipeline.textable import table


def labelled(run: Path) -> list[tuple[float, bool, str]]:
    """(p_yes, is the target, which object) for every verification answer of the run."""
    try:
        episodes = {i: json.loads(ln) for i, ln in enumerate((run / "episodes.jsonl").read_text().splitlines())}
        decisions = [json.loads(ln) for ln in (run / "decisions.jsonl").read_text().splitlines()]
    except (OSError, json.JSONDecodeError) as exc:
        raise UserError(f"{run}: not a finished run of the agent ({exc})") from None
    out = []
    for d in decisions:
        if d.get("kind") not in ("accept", "reject") or "p_yes" not in d:
            continue
        ep = episodes.get(d["index"])
        if ep is None or "goal_objects" not in ep:
            continue
        px, pz = d["point"]
        hit = any(math.hypot(px - gx, pz - gz) <= ep["goal_radius_m"] for gx, gz in ep["goal_objects"])
        out.append((float(d["p_yes"]), hit, f"{run}:{d['index']}:{d.get('object')}"))
    return out


def per_object(rows: list[tuple[float, bool, str]]) -> list[tuple[float, bool]]:
    """(the best p_yes of its verifications, is the target) per object."""
    best: dict[str, tuple[float, bool]] = {}
    for p, y, key in rows:
        if key not in best or p > best[key][0]:
            best[key] = (p, y)
    return list(best.values())


def threshold_table(pairs: list[tuple[float, bool]], thresholds: np.ndarray,
                    objects: list[tuple[float, bool]] | None = None) -> list[dict]:
    rows = []
    for t in thresholds:
        tp = sum(p >= t and y for p, y in pairs)
        fp = sum(p >= t and not y for p, y in pairs)
        pos = sum(y for _, y in pairs)
        row = {"threshold": float(t), "accepted_true": tp, "accepted_false": fp,
               "recall": tp / pos if pos else None, "precision": tp / (tp + fp) if tp + fp else None}
        if objects is not None:
            row["objects_true"] = sum(p >= t and y for p, y in objects)
            row["objects_false"] = sum(p >= t and not y for p, y in objects)
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="calibrate the planner's accept_p_yes on runs of the agent")
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--precision", type=float, default=0.8, help="wanted share of right acceptances")
    args = ap.parse_args(argv)
    try:
        rows3 = [x for r in args.runs for x in labelled(Path(r))]
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not rows3:
        print("error: no verification answers in these runs (did the detector find candidates?)", file=sys.stderr)
        return 2
    pairs = [(p, y) for p, y, _ in rows3]
    objects = per_object(rows3)
    rows = threshold_table(pairs, np.round(np.arange(0.40, 1.0, 0.02), 2), objects)
    print(f"{len(pairs)} verifications: {sum(y for _, y in pairs)} of the target, {sum(not y for _, y in pairs)} not; "
          f"{len(objects)} objects: {sum(y for _, y in objects)} targets, {sum(not y for _, y in objects)} not")
    print(table(rows, [("threshold", "accept_p_yes", ".2f"), ("accepted_true", "true accepted", "d"),
                       ("accepted_false", "false accepted", "d"), ("recall", "recall", ".2f"),
                       ("precision", "precision", ".2f"), ("objects_true", "true objects", "d"),
                       ("objects_false", "false objects", "d")]))
    if not any(not y for _, y in pairs):
        print("no false candidate in these runs: precision cannot be measured here")
    else:
        ok = [r for r in rows if r["precision"] is not None and r["precision"] >= args.precision]
        if ok:
            print(f"lowest threshold with precision >= {args.precision:.2f}: {ok[0]['threshold']:.2f}")
        else:
            print(f"no threshold reaches precision {args.precision:.2f}")
    true_best = [p for p, y in objects if y]
    if true_best:
        print(f"highest threshold accepting every true object: {math.floor(min(true_best) * 100) / 100:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
