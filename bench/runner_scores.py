"""Do the verifier's thresholds carry over to another CenterNet runner? Its scores against the
calibration's runner's, detection by detection, on the same renders.

    python -m bench.runner_scores [--runner fast] [--base bf16] [--json]

The detector verifier accepts an object whose best detector score reaches its category's threshold
(`by_category` in `profiles/rtnav.yaml`), chosen on a calibration set built with one runner
(`docs/results/calibration-512/set.json`: `bf16`, what the graphs' `auto-512` is with native bf16;
before c3e7796 `docs/results/calibration-views/set.json`: `fast-320`). Without native bf16 `auto-512`
is `fast`, whose arithmetic differs (`auto-320`: `bf16-320` against `fast-320`). On the perception
benchmark's lit renders (scenes 101-108), each category's heatmap channels are read by both runners
at a low threshold; detections of the same
label overlapping at IoU >= 0.5 are paired, and per category the benchmark prints the score
differences (runner - base: median, p95 and max of their size) and the pairs where the two fall on
different sides of the verifier's threshold ("flips": a decision the other runner would change).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from bench.perception import CATEGORIES, as_categories, label_map
from bench.perception_set import render_set
from bench.stats import machine, table
from pipeline.errors import UserError
from pipeline.graph import load_doc
from stages.detect.base import Detections, FrameInput, box_iou
from stages.detect.centernet import COCO_LABELS, RUNNER_NAMES, CenterNetDetector, Heads, query_readout
from stages.sim.assets.catalogue import load_catalogue
from stages.sim.render import LIT

ROOT = Path(__file__).resolve().parents[1]
READ_AT = 0.10  # under every category's verifier threshold and query threshold
MATCH_IOU = 0.5


def verifier_thresholds(graph: Path) -> dict[str, float]:
    """Per category, the detector verifier's threshold in `graph` (by_category, else min_score)."""
    doc = load_doc(graph)  # with its `extends` chain
    try:
        v = doc["stages"]["planner"]["params"]["policy"]["verifier"]
    except (KeyError, TypeError) as exc:
        raise UserError(f"{graph}: stages.planner.params.policy.verifier: missing") from exc
    if v.get("name") != "detector":
        raise UserError(f"{graph}: stages.planner.params.policy.verifier.name is {v.get('name')!r}, not 'detector'")
    return {c: float(v.get("by_category", {}).get(c, v.get("min_score", 0.0))) for c in CATEGORIES}


def readout(heads: Heads, labels: dict[str, str], category: str) -> Detections:
    channels = {COCO_LABELS.index(lab): READ_AT for lab, c in labels.items() if c == category}
    return as_categories(query_readout(heads, channels), labels)


def pairs(a: Detections, b: Detections) -> list[tuple[float, float]]:
    """(score in a, score in b) of detections overlapping at MATCH_IOU, greedily by a's score."""
    if not len(a.scores) or not len(b.scores):
        return []
    iou = box_iou(a.boxes, b.boxes)
    taken: set[int] = set()
    out = []
    for i in np.argsort(-a.scores):
        j = next((int(j) for j in np.argsort(-iou[i]) if iou[i, j] >= MATCH_IOU and int(j) not in taken), None)
        if j is not None:
            taken.add(j)
            out.append((float(a.scores[i]), float(b.scores[j])))
    return out


def compare(runner: str, base: str, thresholds: dict[str, float]) -> list[dict]:
    det, ref = CenterNetDetector(runner=runner, threads=1), CenterNetDetector(runner=base, threads=1)
    samples = render_set(load_catalogue(), shading=LIT)
    labels = label_map()
    paired: dict[str, list[tuple[float, float]]] = {c: [] for c in CATEGORIES}
    for s in samples:  # one graph run per render and runner, read for every category
        a, b = det.heads(FrameInput(s.frame.rgb)), ref.heads(FrameInput(s.frame.rgb))
        for c in CATEGORIES:
            paired[c] += pairs(readout(a, labels, c), readout(b, labels, c))
    rows = []
    for c in CATEGORIES:
        got = paired[c]
        d = np.array([x - y for x, y in got], np.float64)
        thr = thresholds[c]
        flips = sum((x >= thr) != (y >= thr) for x, y in got)
        rows.append({"name": f"scores.{c}", "category": c, "runner": det.runner, "base": ref.runner, "pairs": len(got),
                     "median_diff": float(np.median(d)) if len(d) else None,
                     "p95_abs_diff": float(np.percentile(np.abs(d), 95)) if len(d) else None,
                     "max_abs_diff": float(np.abs(d).max()) if len(d) else None,
                     "threshold": thr, "flips": int(flips)})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.runner_scores", description=__doc__.split("\n")[0])
    ap.add_argument("--runner", choices=RUNNER_NAMES, default="fast")
    ap.add_argument("--base", choices=RUNNER_NAMES, default="bf16", help="the calibration set's runner")
    ap.add_argument("--graph", type=Path, default=ROOT / "profiles" / "rtnav.yaml", help="whose verifier thresholds")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    try:
        rows = compare(args.runner, args.base, verifier_thresholds(args.graph))
    except (UserError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"bench": "runner_scores", "machine": machine(), "results": rows}, indent=1))
        return 0
    print(f"{rows[0]['runner']} against {rows[0]['base']}: query-readout scores of the same detections "
          f"(IoU >= {MATCH_IOU}), lit renders of scenes 101-108; flips: pairs on either side of the "
          "verifier's threshold")
    print(table(rows, [("name", "case", "s"), ("pairs", "pairs", "d"), ("median_diff", "median diff", "+.4f"),
                       ("p95_abs_diff", "p95 |diff|", ".4f"), ("max_abs_diff", "max |diff|", ".4f"),
                       ("threshold", "verifier threshold", ".3f"), ("flips", "flips", "d")]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
