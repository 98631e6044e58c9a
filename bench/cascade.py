"""Cheap proposals, careful confirmation: does the look rescue the fast runner's per-category recall?

    python -m bench.cascade [--json] [--quick] [--runner auto-320] [--factors 1,0.75,0.5] [--accepts 0.1,0.177,0.25]

The perception target (each category's query-readout recall >= 0.6 at precision >= 0.5, lit renders
of scenes never tuned on) is missed by the graph's 320-pixel runner on couch and bed, and met by the
512-pixel reference at 2.5x the time a frame (docs/perception.md, Figures). The issue's suggestion:
the fast runner on the whole frame, the reference on the candidate's crop. Here: the fast runner's
query readout at its own thresholds scaled by each `factor` (under 1: more proposals), each
proposal confirmed when the look (`stages.verify.look`: its box expanded, cropped, re-detected by
the reference, the label's channel read at the crop's centre) scores it at `accept` or more (0.177:
the look verifier's calibrated default); per category, recall and precision with counts and 95%
Wilson intervals, beside the fast runner alone and the reference on the whole frame. A second
cascade confirms on the whole frame instead of the crop: the reference's own readout of a category,
run only on the frames where the fast runner proposes it (with the share of frames it ran on,
its cost). The same
lit renders of scenes 101-108 as `bench.perception`; nothing here is chosen on them: the grid is
printed whole.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence

import torch

from bench.perception import CATEGORIES, as_categories, label_map, score_readouts
from bench.perception_set import CategoryScore, Sample, render_set, score
from bench.stats import machine, table, wilson
from pipeline.errors import UserError
from stages.detect.base import Detections, FrameInput
from stages.detect.centernet import RUNNER_NAMES, CenterNetDetector, query_readout, query_thresholds
from stages.planning.policy import LookVerifier
from stages.sim.assets.catalogue import load_catalogue
from stages.sim.render import LIT
from stages.verify.look import LookConfig, Looker

LookFn = Callable[[Sample, tuple[float, ...], str], float]


def labels_of(labels: dict[str, str]) -> dict[str, list[str]]:
    """Category -> its COCO labels (the inverse of bench.perception.label_map)."""
    out: dict[str, list[str]] = {}
    for lab, cat in labels.items():
        out.setdefault(cat, []).append(lab)
    return out


def confirmed(det: Detections, looks: Sequence[float], accept: float) -> Detections:
    """The proposals whose look score reaches `accept`."""
    return det.select([i for i, s in enumerate(looks) if s >= accept])


def scaled(thresholds: dict[int, float], factor: float) -> dict[int, float]:
    """A category's readout thresholds times `factor` (under 1: more, weaker proposals)."""
    return {k: v * factor for k, v in thresholds.items()}


Scores = dict[str, CategoryScore]  # category -> its hits, false positives and objects


def cascade_scores(samples: Sequence[Sample], proposer: CenterNetDetector, look: LookFn, labels: dict[str, str],
                   factors: Sequence[float], accepts: Sequence[float]) -> dict[tuple[float, float], Scores]:
    """Per (factor, accept) and category: proposals at the scaled thresholds, kept when the look
    accepts them. A proposal is looked at once (its score is reused for every accept)."""
    coco_of = labels_of(labels)
    out = {(f, a): {c: CategoryScore() for c in CATEGORIES} for f in factors for a in accepts}
    for s in samples:
        heads = proposer.heads(FrameInput(s.frame.rgb))
        seen: dict[tuple[tuple[float, ...], str], float] = {}
        for c in CATEGORIES:
            own = query_thresholds(coco_of.get(c, []), proposer.runner)
            for f in factors:
                det = query_readout(heads, scaled(own, f))
                looks = []
                for box, lab in zip(det.boxes, det.labels, strict=True):
                    key = (tuple(float(v) for v in box), lab)
                    if key not in seen:
                        seen[key] = look(s, key[0], lab)
                    looks.append(seen[key])
                for a in accepts:
                    score(as_categories(confirmed(det, looks, a), labels), s.truth, c, out[(f, a)][c])
    return out


def frame_cascade_scores(samples: Sequence[Sample], proposer: CenterNetDetector, careful: CenterNetDetector,
                         labels: dict[str, str], factors: Sequence[float]
                         ) -> tuple[dict[float, Scores], dict[float, float]]:
    """Per factor and category: the careful runner's readout of a category on the whole frame, run
    only on frames where the proposer proposes that category (at its thresholds x factor); and per
    factor the share of (frame, category) pairs on which the careful runner ran (its cost)."""
    coco_of = labels_of(labels)
    out = {f: {c: CategoryScore() for c in CATEGORIES} for f in factors}
    ran = dict.fromkeys(factors, 0)
    for s in samples:
        fast = proposer.heads(FrameInput(s.frame.rgb))
        slow = careful.heads(FrameInput(s.frame.rgb))
        for c in CATEGORIES:
            own = query_thresholds(coco_of.get(c, []), proposer.runner)
            theirs = query_readout(slow, query_thresholds(coco_of.get(c, []), careful.runner))
            for f in factors:
                proposed = len(as_categories(query_readout(fast, scaled(own, f)), labels).of({c})) > 0
                ran[f] += proposed
                score(as_categories(theirs if proposed else Detections(), labels), s.truth, c, out[f][c])
    pairs = max(1, len(samples) * len(CATEGORIES))
    return out, {f: n / pairs for f, n in ran.items()}


def readout_scores(samples: Sequence[Sample], det: CenterNetDetector, labels: dict[str, str]) -> Scores:
    """One runner's query readout at its own thresholds (bench.perception's `query` row)."""
    return score_readouts(det, list(samples), labels)["query"]


def rows(case: str, by_cat: Scores) -> list[dict]:
    """One case's per-category figures, and whether each meets the target."""
    out = []
    for c in CATEGORIES:
        sc = by_cat[c]
        found = sc.true_pos + sc.false_pos
        meets = sc.recall >= 0.6 and found > 0 and sc.precision >= 0.5
        out.append({"case": case, "category": c, "hits": sc.true_pos, "objects": sc.truths, "detections": found,
                    "recall": sc.recall, "recall_ci95": wilson(sc.true_pos, sc.truths),
                    "precision": sc.precision if found else None,
                    "precision_ci95": wilson(sc.true_pos, found) if found else None, "meets_target": meets})
    return out


def floats(text: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, not {text!r}") from None
    if not vals or any(not 0 < v <= 2 for v in vals):
        raise argparse.ArgumentTypeError(f"expected numbers in (0, 2], not {text!r}")
    return vals


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.cascade", description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="one scene: a smoke run, its figures meaningless")
    ap.add_argument("--runner", choices=RUNNER_NAMES, default="auto-320",
                    help="the proposing runner (the graphs' before they ran auto-512)")
    ap.add_argument("--factors", type=floats, default=[1.0, 0.75, 0.5], help="proposal thresholds x these")
    ap.add_argument("--accepts", type=floats, default=[0.1, LookVerifier().accept, 0.25],
                    help="look scores to confirm at")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    try:
        catalogue = load_catalogue()
        proposer = CenterNetDetector(runner=args.runner)
        looker = Looker(LookConfig())
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    samples = render_set(catalogue, seeds=(101,), shading=LIT) if args.quick else render_set(catalogue, shading=LIT)
    labels = label_map()

    def look(s: Sample, box: tuple[float, ...], label: str) -> float:
        return looker.score_view(s.frame.rgb, box, label)

    results = rows(f"{proposer.runner} alone", readout_scores(samples, proposer, labels))
    results += rows("reference alone", readout_scores(samples, looker.detector, labels))
    for (f, a), by_cat in cascade_scores(samples, proposer, look, labels, args.factors, args.accepts).items():
        results += rows(f"{proposer.runner} x{f:g} + look >= {a:g}", by_cat)
    framewise, ran = frame_cascade_scores(samples, proposer, looker.detector, labels, args.factors)
    for f, by_cat in framewise.items():
        results += [{**r, "careful_share": ran[f]}
                    for r in rows(f"{proposer.runner} x{f:g} -> reference frame ({ran[f]:.0%} ran)", by_cat)]
    if args.json:
        doc = {"bench": "cascade", "machine": machine(), "renders": len(samples), "shading": "lit",
               "proposer": proposer.runner, "look": LookConfig().model_dump(), "results": results}
        print(json.dumps(doc, indent=1))
        return 0
    m = machine()
    print(f"cascade on {len(samples)} lit renders: {proposer.runner} proposals, the look ({looker.cfg.runner} on the "
          f"crop) confirms; target: recall >= 0.6 at precision >= 0.5 per category; {m['cpus']} CPUs ({m['cpu']})")
    cases = list(dict.fromkeys(r["case"] for r in results))
    table_rows = []
    for case in cases:
        row: dict = {"case": case}
        mine = [r for r in results if r["case"] == case]
        for r in mine:
            p = "-" if r["precision"] is None else f"{r['precision']:.2f}"
            miss = "" if r["meets_target"] else " x"
            row[r["category"]] = f"{r['hits']}/{r['objects']} {r['recall']:.2f} @{p}{miss}"
        row["all six"] = "yes" if all(r["meets_target"] for r in mine) else "no"
        table_rows.append(row)
    print(table(table_rows, [("case", "case", ""), *[(c, c, "") for c in CATEGORIES], ("all six", "all six", "")]))
    print("each cell: hits/objects recall @precision; x: misses the target")
    return 0


if __name__ == "__main__":
    sys.exit(main())
