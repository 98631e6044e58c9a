"""Perception benchmark: detector speed and accuracy on simulator renders, masks, maps, frontiers.

    python -m bench.perception [--json] [--quick] [--shading flat|lit|both] [--runner R]

- detector: CenterNet ms per frame at its 512x512 input, 1 and 2 torch threads (median);
- recall/precision per category of CenterNet (`--runner`, default the 512 px reference; the
  graphs run auto-512) on a fixed, seeded set of 320x240 renders
  (bench.perception_set, scenes 101-108, never used for tuning), a hit being IoU >= 0.5 with an
  object covering >= 2% of the image; detector labels are mapped to categories by the same MiniLM
  matching the agent uses; two readouts: `topk` (the graph's top-k at the threshold, 0.25) and
  `query` (the category's heatmap channels at their own thresholds, as after `set_queries`; chosen
  by bench.query_thresholds on scenes 201-208); each for the original `flat` renders and the `lit`
  ones (`--shading`, default both, on the same poses); letterboxed input (our default) beside
  stretched input (human's) for flat top-k; the same again as counts with 95% Wilson intervals
  (bed, toilet and plant have about ten objects each: one object moves recall by 0.1);
- mask_iou: the box-prompted depth mask (MobileSAM stand-in) against the simulator's instance
  mask, prompted with the true box, mean over those objects (per shading);
- map_update: obstacle map + explored area from one 320x240 depth frame; frontiers: extraction
  on a 1000x1000 map built along a path through a generated apartment;
- runner_vs_tfjs: our torch runner against the TF.js outputs kept as test fixtures;
- detector.variant: each CenterNet runner preset (reference, fast, bf16, smaller inputs) side by
  side, 1 and 2 threads: ms per frame, speed-up over the reference, achieved GFLOP/s against a
  matmul probe, error against TF.js, pooled recall/precision on the renders (bench.detector_variants).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import torch

from bench.detector_variants import variant_results
from bench.mapping_timing import time_frontiers, time_map_update
from bench.perception_set import CategoryScore, render_set, score
from bench.stats import machine, table, wilson
from pipeline.errors import UserError
from stages.detect.base import Detections, FrameInput
from stages.detect.centernet import COCO_LABELS, RUNNER_NAMES, CenterNetDetector, query_readout, query_thresholds
from stages.detect.masks import box_mask, floor_pixels, mask_iou
from stages.detect.vocab import match_labels
from stages.sim.assets.catalogue import load_catalogue
from stages.sim.render import FLAT, LIT, CameraConfig, ShadingConfig
from tools.reference_check import max_abs_err_vs_reference

CATEGORIES = ("couch", "bed", "toilet", "tv", "chair", "plant")
GOAL_NAME = {"couch": "sofa", "bed": "bed", "toilet": "toilet", "tv": "tv_monitor", "chair": "chair",
             "plant": "plant"}  # what an HM3D episode calls each
SHADINGS: dict[str, ShadingConfig] = {"flat": FLAT, "lit": LIT}
READOUTS = ("topk", "query")


def label_map() -> dict[str, str]:
    """COCO label -> our category, by matching each goal name as an episode would."""
    out = {}
    for cat, goal in GOAL_NAME.items():
        for lab in match_labels(goal, COCO_LABELS).labels:
            out.setdefault(lab, cat)
    return out


def as_categories(det: Detections, labels: dict[str, str]) -> Detections:
    keep = [i for i, lab in enumerate(det.labels) if lab in labels]
    d = det.select(keep)
    return Detections(d.boxes, d.scores, [labels[lab] for lab in d.labels])


def suffix(shading: str, readout: str) -> str:
    """Case-name suffix: '' for the original (flat, top-k), else '.lit', '.query', '.lit.query'."""
    return ("" if shading == "flat" else f".{shading}") + ("" if readout == "topk" else f".{readout}")


def score_readouts(det: CenterNetDetector, samples: list, labels: dict[str, str]
                   ) -> dict[str, dict[str, CategoryScore]]:
    """Per readout and category, on one graph run per render: the top-k at det.threshold, and each
    category's own channels read from the heatmap (what the detect stage does for its target)."""
    coco_of: dict[str, list[str]] = {}
    for lab, cat in labels.items():
        coco_of.setdefault(cat, []).append(lab)
    out = {r: {c: CategoryScore() for c in CATEGORIES} for r in READOUTS}
    for s in samples:
        heads = det.heads(FrameInput(s.frame.rgb))
        topk = as_categories(det.topk(heads), labels)
        for c in CATEGORIES:
            score(topk, s.truth, c, out["topk"][c])
            query = as_categories(query_readout(heads, query_thresholds(coco_of.get(c, []), det.runner)), labels)
            score(query, s.truth, c, out["query"][c])
    return out


def mask_ious(samples: list) -> list[float]:
    ious = []
    cam = CameraConfig()
    for s in samples:
        floor = floor_pixels(s.frame.depth, cam.hfov_deg, cam.camera_height, s.pose.pitch)
        for t in s.truth:
            if t.category in CATEGORIES and t.coverage >= 0.02:
                m = box_mask(s.frame.depth, t.box, max_depth=cam.max_depth, floor=floor)
                ious.append(mask_iou(m, s.frame.instance == t.instance))
    return ious


def time_detector(det: CenterNetDetector, frames: list[np.ndarray], threads: int) -> list[float]:
    torch.set_num_threads(threads)
    det.detect(FrameInput(frames[0]))  # warm-up
    out = []
    for rgb in frames:
        t = time.perf_counter()
        det.detect(FrameInput(rgb))
        out.append((time.perf_counter() - t) * 1e3)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.perception", description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="fewer scenes and repetitions (a smoke run)")
    ap.add_argument("--shading", choices=("flat", "lit", "both"), default="both",
                    help="renders scored: the original flat shading, the lit one, or both side by side")
    ap.add_argument("--runner", choices=RUNNER_NAMES, default="reference",
                    help="the CenterNet runner scored on the renders (the graphs run auto-512); the timing, "
                         "TF.js check and variants table are the same for every choice")
    args = ap.parse_args(argv)
    shadings = ("flat", "lit") if args.shading == "both" else (args.shading,)
    try:
        catalogue = load_catalogue()
        det = CenterNetDetector()
        scored = det if args.runner == "reference" else CenterNetDetector(runner=args.runner)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    seeds = (101,) if args.quick else None  # quick: a smoke run of every case, its figures meaningless
    sets = {sh: render_set(catalogue, seeds=seeds, shading=SHADINGS[sh]) if seeds
            else render_set(catalogue, shading=SHADINGS[sh]) for sh in shadings}
    samples = sets[shadings[0]]
    reps = 3 if args.quick else 20
    frames = [s.frame.rgb for s in samples[:reps]]
    results: list[dict] = []
    for threads in (1, 2):
        t = time_detector(det, frames, threads)
        results.append({"name": "detector", "backend": "centernet", "threads": threads, "input": "512x512",
                        "p50_ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95)), "frames": len(t)})
    labels = label_map()
    stretch: dict[str, CategoryScore] = {}
    if "flat" in shadings:
        scored.fit = "stretch"
        stretch = {c: CategoryScore() for c in CATEGORIES}
        for s in sets["flat"]:
            d = as_categories(scored.detect(FrameInput(s.frame.rgb)), labels)
            for c in CATEGORIES:
                score(d, s.truth, c, stretch[c])
        scored.fit = "letterbox"
    for sh in shadings:
        by_readout = score_readouts(scored, sets[sh], labels)
        for readout in READOUTS:
            tail = suffix(sh, readout)
            recalls, precisions = [], []
            for c in CATEGORIES:
                sc = by_readout[readout][c]
                coco = [lab for lab, cat in labels.items() if cat == c]
                thr = scored.threshold if readout == "topk" else {
                    COCO_LABELS[k]: v for k, v in query_thresholds(coco, scored.runner).items()}
                common = {"category": c, "shading": sh, "readout": readout, "threshold": thr, "objects": sc.truths}
                found = sc.true_pos + sc.false_pos
                r = {"name": f"recall.{c}{tail}", "value": sc.recall, "hits": sc.true_pos,
                     "ci95": wilson(sc.true_pos, sc.truths), **common}
                p = {"name": f"precision.{c}{tail}", "value": sc.precision, "detections": found,
                     "hits": sc.true_pos, "ci95": wilson(sc.true_pos, found), **common}
                if sh == "flat" and readout == "topk":
                    r["stretch"], p["stretch"] = stretch[c].recall, stretch[c].precision
                results += [r, p]
                recalls.append(sc.recall)
                precisions.append(sc.precision)
            results.append({"name": f"recall.mean{tail}", "value": float(np.nanmean(recalls)), "shading": sh,
                            "readout": readout})
            results.append({"name": f"precision.mean{tail}", "value": float(np.nanmean(precisions))
                            if not np.isnan(precisions).all() else float("nan"), "shading": sh, "readout": readout})
    for sh in shadings:
        ious = mask_ious(sets[sh])
        results.append({"name": "mask_iou" + ("" if sh == "flat" else f".{sh}"), "shading": sh,
                        "value": float(np.mean(ious)), "median": float(np.median(ious)), "objects": len(ious)})
    torch.set_num_threads(1)
    mu = time_map_update(10 if args.quick else 40)
    results.append({"name": "map_update", "width": 320, "height": 240, "p50_ms": float(np.median(mu)),
                    "p95_ms": float(np.percentile(mu, 95))})
    fr = time_frontiers(10 if args.quick else 40)
    results.append({"name": "frontiers", "width": 1000, "height": 1000, "p50_ms": float(np.median(fr)),
                    "p95_ms": float(np.percentile(fr, 95))})
    results.append({"name": "runner_vs_tfjs", "max_abs_err": max_abs_err_vs_reference(det.model)})
    results.extend(variant_results(frames, samples[:6] if args.quick else samples, labels, CATEGORIES))
    extra = {"renders": len(samples), "render_size": "320x240", "label_map": labels, "scored_runner": scored.runner}
    if args.json:
        clean = [{k: (None if isinstance(v, float) and v != v else v) for k, v in r.items()} for r in results]
        print(json.dumps({"bench": "perception", "machine": machine(), "results": clean, **extra}, indent=1))
        return 0
    m = machine()
    print(f"perception benchmark: {len(samples)} renders at 320x240 ({' and '.join(shadings)} shading); "
          f"{m['cpus']} CPUs ({m['cpu']})")
    print(table([r for r in results if r["name"] == "detector"],
                [("backend", "detector", ""), ("input", "input", ""), ("threads", "threads", "d"),
                 ("p50_ms", "p50 ms", ".1f"), ("p95_ms", "p95 ms", ".1f")]))
    by = {r["name"]: r for r in results}
    rows = []
    for c in (*CATEGORIES, "mean"):
        objects = sum(by[f"recall.{k}{suffix(shadings[0], 'topk')}"]["objects"] for k in CATEGORIES) \
            if c == "mean" else by[f"recall.{c}{suffix(shadings[0], 'topk')}"]["objects"]
        row: dict = {"category": c, "objects": objects}
        for sh in shadings:
            for readout in READOUTS:
                tail = suffix(sh, readout)
                row[f"r{tail}"] = by[f"recall.{c}{tail}"]["value"]
                row[f"p{tail}"] = by[f"precision.{c}{tail}"]["value"]
        if "flat" in shadings and c != "mean":
            row["r_s"], row["p_s"] = by[f"recall.{c}"]["stretch"], by[f"precision.{c}"]["stretch"]
        rows.append(row)
    cols = [("category", "category", ""), ("objects", "objects", "d")]
    for sh in shadings:
        for readout in READOUTS:
            tail = suffix(sh, readout)
            cols += [(f"r{tail}", f"R {sh} {readout}", ".2f"), (f"p{tail}", f"P {sh} {readout}", ".2f")]
    if "flat" in shadings:
        cols += [("r_s", "R flat stretched", ".2f"), ("p_s", "P flat stretched", ".2f")]
    for r in rows:
        for key, _, _ in cols:
            r.setdefault(key, float("nan"))
    print(f"\ncenternet runner {scored.runner}, recall (R) and precision (P): top-k at threshold "
          f"{scored.threshold}, query at each category's own thresholds (IoU >= 0.5, objects covering >= 2%):")
    print(table(rows, cols))
    print("\nthe same as counts, with 95% Wilson intervals (a few dozen objects: read a miss by its interval):")
    print(table(count_rows(by, shadings), [("category", "category", ""), ("shading", "shading", ""),
                                           ("readout", "readout", ""), ("recall", "recall", ""),
                                           ("precision", "precision", "")]))
    print()
    print(table([r for r in results if r["name"] in ("map_update", "frontiers")],
                [("name", "mapping", ""), ("width", "width", "d"), ("height", "height", "d"),
                 ("p50_ms", "p50 ms", ".2f"), ("p95_ms", "p95 ms", ".2f")]))
    err = next(r for r in results if r["name"] == "runner_vs_tfjs")
    print()
    for sh in shadings:
        iou = by["mask_iou" + ("" if sh == "flat" else f".{sh}")]
        print(f"mask IoU, {sh} renders (box-prompted depth mask vs instance mask): mean {iou['value']:.3f}, "
              f"median {iou['median']:.3f} over {iou['objects']} objects")
    print(f"torch runner vs TF.js reference: max abs error {err['max_abs_err']:.2e}")
    print_variants([r for r in results if r["name"] == "detector.variant"])
    return 0


def count_rows(by: dict[str, dict], shadings: tuple[str, ...]) -> list[dict]:
    """Per category, shading and readout: hits / objects and hits / detections with their intervals."""
    def cell(row: dict, of: str) -> str:
        lo, hi = row["ci95"]
        return f"{row['hits']}/{row[of]} [{lo:.2f}, {hi:.2f}]"

    rows = []
    for c in CATEGORIES:
        for sh in shadings:
            for readout in READOUTS:
                tail = suffix(sh, readout)
                rows.append({"category": c, "shading": sh, "readout": readout,
                             "recall": cell(by[f"recall.{c}{tail}"], "objects"),
                             "precision": cell(by[f"precision.{c}{tail}"], "detections")})
    return rows


def print_variants(rows: list[dict]) -> None:
    """The runner variants table (bench.detector_variants)."""
    print("\ncenternet runner variants (frames interleaved; errors vs TF.js at 512, n/a at other inputs; "
          "recall/precision pooled over the categories):")
    print(table(rows, [("runner", "runner", ""), ("input", "input", ""), ("threads", "threads", "d"),
                       ("p50_ms", "p50 ms", ".1f"), ("p95_ms", "p95 ms", ".1f"),
                       ("speedup_vs_reference", "x ref", ".2f"), ("achieved_gflops", "GFLOP/s", ".0f"),
                       ("matmul_gflops", "matmul GFLOP/s", ".0f"), ("hw_ratio", "of matmul", ".2f"),
                       ("row_box_err", "box err", ".1e"), ("row_score_err", "score err", ".1e"),
                       ("det_box_err", "det box err", ".1e"), ("det_score_err", "det score err", ".1e"),
                       ("recall", "recall", ".3f"), ("precision", "precision", ".3f")]))


if __name__ == "__main__":
    sys.exit(main())
