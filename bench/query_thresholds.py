"""Choosing the query readout's per-label thresholds (stages.detect.centernet.QUERY_THRESHOLDS).

    python -m bench.query_thresholds [--json] [--shading flat|lit] [--precision P]

On renders of scenes 201-208 (the perception benchmark reports on 101-108, never these), each
category's heatmap channels are read at every threshold from 0.05 to 0.50; the one chosen is the
lowest whose precision reaches `--precision` (default 0.6, a margin over the 0.5 target), or the
threshold of the best precision when none does.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from bench.perception import CATEGORIES, SHADINGS, as_categories, label_map
from bench.perception_set import CategoryScore, render_set, score
from bench.stats import machine, table
from pipeline.errors import UserError
from stages.detect.base import FrameInput
from stages.detect.centernet import COCO_LABELS, RUNNERS, CenterNetDetector, query_readout
from stages.sim.assets.catalogue import load_catalogue

TUNING_SEEDS = (201, 202, 203, 204, 205, 206, 207, 208)
GRID = np.round(np.arange(0.05, 0.505, 0.01), 2)


def sweep(det: CenterNetDetector, samples: list, labels: dict[str, str]) -> dict[str, list[CategoryScore]]:
    """Per category, a CategoryScore per GRID threshold (one graph run per render)."""
    coco_of: dict[str, list[int]] = {}
    for lab, cat in labels.items():
        coco_of.setdefault(cat, []).append(COCO_LABELS.index(lab))
    out = {c: [CategoryScore() for _ in GRID] for c in CATEGORIES}
    for s in samples:
        heads = det.heads(FrameInput(s.frame.rgb))
        for c in CATEGORIES:
            # NMS over all peaks, then the threshold: the same as thresholding first (greedy by score)
            d = as_categories(query_readout(heads, {k: float(GRID[0]) for k in coco_of.get(c, [])}), labels)
            for i, thr in enumerate(GRID):
                score(d.select(d.scores >= thr), s.truth, c, out[c][i])
    return out


def choose(scores: list[CategoryScore], precision: float) -> int:
    """Index into GRID: the lowest threshold reaching `precision`, else the most precise one."""
    p = np.array([s.precision for s in scores], np.float64)
    ok = np.flatnonzero(np.nan_to_num(p, nan=0.0) >= precision)
    return int(ok[0]) if len(ok) else int(np.nanargmax(np.nan_to_num(p, nan=-1.0)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.query_thresholds", description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--shading", choices=("flat", "lit"), default="lit")
    ap.add_argument("--precision", type=float, default=0.6)
    ap.add_argument("--seeds", type=int, nargs="*", default=list(TUNING_SEEDS))
    ap.add_argument("--runner", choices=tuple(RUNNERS), default="reference",
                    help="the CenterNet runner the thresholds are for (the graphs use auto-512: bf16 or fast)")
    args = ap.parse_args(argv)
    if set(args.seeds) & set(range(101, 109)):
        print("bench.query_thresholds: scenes 101-108 are the perception benchmark's, not for tuning", file=sys.stderr)
        return 2
    try:
        catalogue = load_catalogue()
        det = CenterNetDetector(runner=args.runner)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    samples = render_set(catalogue, seeds=tuple(args.seeds), shading=SHADINGS[args.shading])
    labels = label_map()
    swept = sweep(det, samples, labels)
    results = []
    for c in CATEGORIES:
        i = choose(swept[c], args.precision)
        sc = swept[c][i]
        results.append({"name": f"threshold.{c}", "value": float(GRID[i]), "recall": sc.recall,
                        "precision": sc.precision, "objects": sc.truths,
                        "labels": [lab for lab, cat in labels.items() if cat == c]})
    if args.json:
        clean = [{k: (None if isinstance(v, float) and v != v else v) for k, v in r.items()} for r in results]
        print(json.dumps({"bench": "query_thresholds", "machine": machine(), "shading": args.shading,
                          "seeds": args.seeds, "renders": len(samples), "results": clean}, indent=1))
        return 0
    print(f"query thresholds: {len(samples)} {args.shading} renders of scenes {args.seeds}, "
          f"lowest threshold with precision >= {args.precision}")
    print(table(results, [("name", "case", ""), ("value", "threshold", ".2f"), ("objects", "objects", "d"),
                          ("recall", "recall", ".2f"), ("precision", "precision", ".2f")]))
    pairs = ", ".join(f'"{lab}": {r["value"]:.2f}' for r in results for lab in r["labels"])
    print(f'QUERY_THRESHOLDS["{args.runner}"] = {{{pairs}}}')
    return 0


if __name__ == "__main__":
    sys.exit(main())
