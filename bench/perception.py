"""Perception benchmark: detector speed and accuracy on simulator renders, masks, maps, frontiers.

    python -m bench.perception [--json] [--quick]

- detector: CenterNet ms per frame at its 512x512 input, 1 and 2 torch threads (median);
- recall/precision per category of CenterNet at its threshold on a fixed, seeded set of 320x240
  renders (bench.perception_set), a hit being IoU >= 0.5 with an object covering >= 2% of the
  image; detector labels are mapped to categories by the same MiniLM matching the agent uses;
  letterboxed input (our default) beside stretched input (human's);
- mask_iou: the box-prompted depth mask (MobileSAM stand-in) against the simulator's instance
  mask, prompted with the true box, mean over those objects;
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
from bench.stats import machine, table
from pipeline.errors import UserError
from stages.detect.base import Detections, FrameInput
from stages.detect.centernet import COCO_LABELS, CenterNetDetector
from stages.detect.masks import box_mask, floor_pixels, mask_iou
from stages.detect.reference_check import max_abs_err_vs_reference
from stages.detect.vocab import match_labels
from stages.sim.assets.catalogue import load_catalogue
from stages.sim.render import CameraConfig

CATEGORIES = ("couch", "bed", "toilet", "tv", "chair", "plant")
GOAL_NAME = {"couch": "sofa", "bed": "bed", "toilet": "toilet", "tv": "tv_monitor", "chair": "chair",
             "plant": "plant"}  # what an HM3D episode calls each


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
    args = ap.parse_args(argv)
    try:
        catalogue = load_catalogue()
        det = CenterNetDetector()
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    seeds = (101, 102) if args.quick else None
    samples = render_set(catalogue, seeds=seeds) if seeds else render_set(catalogue)
    reps = 5 if args.quick else 20
    frames = [s.frame.rgb for s in samples[:reps]]
    results: list[dict] = []
    for threads in (1, 2):
        t = time_detector(det, frames, threads)
        results.append({"name": "detector", "backend": "centernet", "threads": threads, "input": "512x512",
                        "p50_ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95)), "frames": len(t)})
    labels = label_map()
    per_fit: dict[str, dict[str, CategoryScore]] = {}
    for fit in ("letterbox", "stretch"):
        det.fit = fit
        scores = {c: CategoryScore() for c in CATEGORIES}
        for s in samples:
            d = as_categories(det.detect(FrameInput(s.frame.rgb)), labels)
            for c in CATEGORIES:
                score(d, s.truth, c, scores[c])
        per_fit[fit] = scores
    det.fit = "letterbox"
    for c in CATEGORIES:
        sc, st = per_fit["letterbox"][c], per_fit["stretch"][c]
        common = {"category": c, "threshold": det.threshold, "objects": sc.truths}
        results.append({"name": f"recall.{c}", "value": sc.recall, "stretch": st.recall, **common})
        results.append({"name": f"precision.{c}", "value": sc.precision, "stretch": st.precision,
                        "detections": sc.true_pos + sc.false_pos, **common})
    ious = []
    cam = CameraConfig()
    for s in samples:
        floor = floor_pixels(s.frame.depth, cam.hfov_deg, cam.camera_height, s.pose.pitch)
        for t in s.truth:
            if t.category in CATEGORIES and t.coverage >= 0.02:
                m = box_mask(s.frame.depth, t.box, max_depth=cam.max_depth, floor=floor)
                ious.append(mask_iou(m, s.frame.instance == t.instance))
    results.append({"name": "mask_iou", "value": float(np.mean(ious)), "median": float(np.median(ious)),
                    "objects": len(ious)})
    torch.set_num_threads(1)
    mu = time_map_update(10 if args.quick else 40)
    results.append({"name": "map_update", "width": 320, "height": 240, "p50_ms": float(np.median(mu)),
                    "p95_ms": float(np.percentile(mu, 95))})
    fr = time_frontiers(10 if args.quick else 40)
    results.append({"name": "frontiers", "width": 1000, "height": 1000, "p50_ms": float(np.median(fr)),
                    "p95_ms": float(np.percentile(fr, 95))})
    results.append({"name": "runner_vs_tfjs", "max_abs_err": max_abs_err_vs_reference(det.model)})
    results.extend(variant_results(frames, samples, labels, CATEGORIES))
    extra = {"renders": len(samples), "render_size": "320x240", "label_map": labels}
    if args.json:
        clean = [{k: (None if isinstance(v, float) and v != v else v) for k, v in r.items()} for r in results]
        print(json.dumps({"bench": "perception", "machine": machine(), "results": clean, **extra}, indent=1))
        return 0
    m = machine()
    print(f"perception benchmark: {len(samples)} renders at 320x240; {m['cpus']} CPUs ({m['cpu']})")
    print(table([r for r in results if r["name"] == "detector"],
                [("backend", "detector", ""), ("input", "input", ""), ("threads", "threads", "d"),
                 ("p50_ms", "p50 ms", ".1f"), ("p95_ms", "p95 ms", ".1f")]))
    rows = []
    for c in CATEGORIES:
        r = next(x for x in results if x["name"] == f"recall.{c}")
        p = next(x for x in results if x["name"] == f"precision.{c}")
        rows.append({"category": c, "objects": r["objects"], "recall": r["value"], "precision": p["value"],
                     "recall_s": r["stretch"], "precision_s": p["stretch"]})
    print(f"\ncenternet at threshold {det.threshold} (IoU >= 0.5, objects covering >= 2%):")
    print(table(rows, [("category", "category", ""), ("objects", "objects", "d"), ("recall", "recall", ".2f"),
                       ("precision", "precision", ".2f"), ("recall_s", "recall (stretched)", ".2f"),
                       ("precision_s", "precision (stretched)", ".2f")]))
    print()
    print(table([r for r in results if r["name"] in ("map_update", "frontiers")],
                [("name", "mapping", ""), ("width", "width", "d"), ("height", "height", "d"),
                 ("p50_ms", "p50 ms", ".2f"), ("p95_ms", "p95 ms", ".2f")]))
    iou = next(r for r in results if r["name"] == "mask_iou")
    err = next(r for r in results if r["name"] == "runner_vs_tfjs")
    print(f"\nmask IoU (box-prompted depth mask vs instance mask): mean {iou['value']:.3f}, "
          f"median {iou['median']:.3f} over {iou['objects']} objects")
    print(f"torch runner vs TF.js reference: max abs error {err['max_abs_err']:.2e}")
    print_variants([r for r in results if r["name"] == "detector.variant"])
    return 0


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
