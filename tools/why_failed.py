"""Why each failed episode of a run failed, one line each, from its rows and `decisions.jsonl`.

    python -m tools.why_failed RUN [RUN ...]     # run folders, or folders holding them (an eval's)

An episode's last accepted object is judged by the oracle stand-in's rule (its point within the
row's `goal_radius_m` of a goal object, the sim's truth): a stop `found` at an object that is not a
target is a **wrong object**; one at a target that the benchmark did not count is **short** (by its
`dtg_m`). An `explored` or `timeout` end says whether anything was accepted, what became of it
(given up: no path or no progress; relabelled; lost), and from the episode's last object graph
(`objects.jsonl`) what the detector made of the target: objects under its name (exact names and
synonyms), confirmed or not, their best score, and whether one stood at a goal object. Also counted
per run: stops whose object's label at the stop was not the label it was accepted as.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.errors import UserError
from stages.detect.vocab import phrases

GIVEN_UP = ("target_unreachable", "target_stuck", "target_relabelled", "target_lost", "reject")


@dataclass
class Failure:
    episode: str
    category: str
    kind: str  # wrong object | short | explored | timeout | other
    why: str


def _jsonl(path: Path) -> list[dict[str, Any]]:
    try:
        return [json.loads(s) for s in path.read_text().splitlines() if s.strip()]
    except (OSError, json.JSONDecodeError) as exc:
        raise UserError(f"{path}: not readable as JSON lines ({exc})") from None


def by_episode(decisions: list[dict[str, Any]]) -> list[list[dict[str, Any]]]:
    """The run's decisions split by episode, in the order the episodes ran (their `index`)."""
    order: list[int] = []
    groups: dict[int, list[dict[str, Any]]] = {}
    for d in decisions:
        if d["index"] not in groups:
            order.append(d["index"])
            groups[d["index"]] = []
        groups[d["index"]].append(d)
    return [groups[i] for i in order]


def is_target(point: list[float] | None, row: dict[str, Any]) -> bool | None:
    """The oracle's rule on an accepted object's goal point; None where the row has no truth."""
    goals, radius = row.get("goal_objects"), row.get("goal_radius_m")
    if point is None or goals is None or radius is None:
        return None
    return any(math.hypot(g[0] - point[0], g[1] - point[1]) <= radius for g in goals)


def _nearest_goal_m(point: list[float], row: dict[str, Any]) -> float:
    return min(math.hypot(g[0] - point[0], g[1] - point[1]) for g in row["goal_objects"])


def names_target(label: str, category: str) -> bool:
    """A detector label for the target: its name, a synonym, or a label with one as a word (COCO's
    `potted plant` for `plant`). The agent matches by embeddings too; this reads without a model."""
    names = phrases(category)
    return label.lower() in names or any(n in label.lower().split() for n in names)


def target_seen(row: dict[str, Any], objects: list[dict[str, Any]]) -> str:
    """What the episode's last object graph holds under the target's names."""
    mine = [o for o in objects if names_target(o["label"], row["object_category"])]
    if not mine:
        return f"no object labelled {row['object_category']} in the graph"
    at = [o for o in mine if is_target([o["centroid"][0], o["centroid"][2]], row)]
    best = max(o["score"] for o in mine)
    return (f"{len(mine)} objects as {'/'.join(sorted({o['label'] for o in mine}))} (confirmed "
            f"{sum(o['confirmed'] for o in mine)}, best score {best:.2f}), {len(at)} at a goal object"
            + (f" (best {max(o['score'] for o in at):.2f})" if at else ""))


def explain(row: dict[str, Any], decisions: list[dict[str, Any]],
            objects: list[dict[str, Any]] | None = None) -> Failure:
    """One failed episode's class and reason (`objects`: its last object graph, where kept)."""
    end = row.get("end_reason", "?")
    accepts = [d for d in decisions if d["kind"] == "accept"]
    stop = next((d for d in reversed(decisions) if d["kind"] == "stop"), None)
    last = accepts[-1] if accepts else None
    target = is_target(last.get("point") if last else None, row)
    seen = f"{len(accepts)} accepted" if accepts else "nothing accepted"
    if end == "stop: found" and last is not None:
        label = f"{stop.get('accepted_label', '?')} -> {stop.get('label', '?')}" if stop else "?"
        how = f"{last['reason']} from {last.get('distance_m', math.nan):.1f} m"
        if target is False:
            return Failure(row["episode_id"], row["object_category"], "wrong object",
                           f"stopped at a {label} accepted by {how}, {_nearest_goal_m(last['point'], row):.1f} m "
                           f"from the nearest {row['object_category']}")
        if target is None:
            return Failure(row["episode_id"], row["object_category"], "other",
                           f"stopped at a {label} accepted by {how}; the row has no truth to judge it by")
        return Failure(row["episode_id"], row["object_category"], "short",
                       f"stopped {row.get('dtg_m', math.nan):.2f} m from the success region at a target ({label}, "
                       f"{how})")
    fates = Counter(d["kind"] for d in decisions if d["kind"] in GIVEN_UP)
    fate = ", ".join(f"{k} x{v}" for k, v in sorted(fates.items()))
    kind = "explored" if end == "stop: explored" else "timeout" if end == "timeout" else "other"
    why = f"{end}: {seen}" + (f" ({fate})" if fate else "")
    if objects is not None:
        why += f"; {target_seen(row, objects)}"
    if stop is not None and stop.get("reason"):
        why += f"; the stop: {stop['reason']}"
    return Failure(row["episode_id"], row["object_category"], kind, why)


def run_failures(run: Path) -> tuple[list[dict[str, Any]], list[Failure], int]:
    """The run's rows, its failures, and its stops at an object relabelled since its acceptance."""
    rows = _jsonl(run / "episodes.jsonl")
    decisions = _jsonl(run / "decisions.jsonl")
    dumps = _jsonl(run / "objects.jsonl") if (run / "objects.jsonl").exists() else []
    graphs = {d["episode"]: d["objects"] for d in dumps}
    if dumps:  # the object graph's dumps name each index's episode: join by it
        episode_of = {d["index"]: d["episode"] for d in dumps}
        by_id: dict[str, list[dict[str, Any]]] = {}
        for d in decisions:
            by_id.setdefault(episode_of.get(d["index"], "?"), []).append(d)
        groups = [by_id.get(r["episode_id"], []) for r in rows]
    else:  # in the order the episodes ran
        groups = by_episode(decisions)
        if len(groups) != len(rows):
            raise UserError(f"{run}: {len(rows)} episode rows but decisions for {len(groups)} episodes")
    failures = [explain(r, g, graphs.get(r["episode_id"])) for r, g in zip(rows, groups, strict=True)
                if not r.get("success")]
    relabelled = sum(1 for g in groups for d in g
                     if d["kind"] == "stop" and d.get("label") and d.get("label") != d.get("accepted_label"))
    return rows, failures, relabelled


def run_folders(path: Path) -> list[Path]:
    """`path` if it is a run folder (it has `episodes.jsonl`), else the run folders under it (an
    eval's `NAME/MODE/rNNNN/`), in order; none is an error naming the path."""
    if (path / "episodes.jsonl").exists():
        return [path]
    found = sorted(f.parent for f in path.rglob("episodes.jsonl")) if path.is_dir() else []
    if not found:
        raise UserError(f"{path}: no run folder (episodes.jsonl) in it or under it")
    return found


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.why_failed", description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path)
    args = p.parse_args(argv)
    try:
        results = [(run, *run_failures(run)) for path in args.runs for run in run_folders(path)]
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for run, rows, failures, relabelled in results:
        print(f"{run}: {_tally(len(rows), failures, relabelled)}")
        for f in failures:
            print(f"  {f.episode:>6} {f.category:<8} {f.kind:<12} {f.why}")
    groups: dict[Path, list] = {}  # an eval's runs of one agent and mode share a folder: a total each
    for r in results:
        groups.setdefault(r[0].parent, []).append(r)
    for parent, group in groups.items():
        if len(group) < 2:
            continue
        tally = _tally(sum(len(rows) for _, rows, _, _ in group), [f for _, _, fs, _ in group for f in fs],
                       sum(r for *_, r in group))
        print(f"{parent}: all {len(group)} runs: {tally}")
    return 0


def _tally(n: int, failures: list[Failure], relabelled: int) -> str:
    kinds = Counter(f.kind for f in failures)
    return (f"{n - len(failures)} of {n} succeeded; failed: "
            + (", ".join(f"{k} x{v}" for k, v in kinds.most_common()) or "none")
            + f"; stops at a relabelled object: {relabelled}")


if __name__ == "__main__":
    sys.exit(main())
