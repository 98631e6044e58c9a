"""CenterNet runner variants side by side (stages.detect.centernet.RUNNERS), for bench.perception.

Per variant: ms per frame (frames interleaved across variants, so machine noise hits all alike),
accuracy against the TF.js fixtures, pooled recall and precision on the benchmark renders, and
achieved GFLOP/s against a matmul probe of the same dtype on this machine.

Accuracy against TF.js: `row_*` compare the graph's 100 output rows one by one (what the runner
tests bound; only meaningful while the candidate order is TF.js's, i.e. float32); `det_*` match
each TF.js detection scoring >= the detector threshold to the variant's row of the same class
with the nearest box (order-free: the figure for reduced precision), `missed` counting those
without one; `kp_err` is the largest difference on the dense keypoint heatmap. Inputs other than
512 have no TF.js reference (TF.js ran the graph at 512 only): None.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from bench.perception_set import CategoryScore, score
from stages.detect.base import Detections, FrameInput
from stages.detect.centernet import RUNNERS, CenterNetDetector
from stages.detect.centernet_model import DETECTIONS, INPUT, KEYPOINTS, centernet_outputs, load_centernet
from stages.detect.cpu_bf16 import bf16_convolutions
from tools.reference_check import load_fixtures

_FLOPS: dict[int, float] = {}


def matmul_gflops(dtype: torch.dtype = torch.float32, n: int = 1024, reps: int = 10) -> float:
    """GFLOP/s of an n x n matmul at the current torch thread count (median of `reps`): the hardware probe."""
    a, b = torch.rand(n, n).to(dtype), torch.rand(n, n).to(dtype)
    for _ in range(2):
        a @ b
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        a @ b
        ts.append(time.perf_counter() - t)
    return 2 * n ** 3 / float(np.median(ts)) / 1e9


def centernet_gflop(size: int) -> float:
    """GFLOP of one CenterNet frame at `size` x `size`, counted by torch's flop counter on the reference runner."""
    if size not in _FLOPS:
        model = load_centernet(input_size=size)
        counter = FlopCounterMode(display=False)
        with counter:
            model.run({INPUT: torch.zeros(1, size, size, 3)}, [DETECTIONS])
        _FLOPS[size] = counter.get_total_flops() / 1e9
    return _FLOPS[size]


def time_interleaved(dets: dict[str, CenterNetDetector], frames: Sequence[np.ndarray], threads: int
                     ) -> dict[str, list[float]]:
    """ms per frame of each detector, every frame run by each in turn."""
    torch.set_num_threads(threads)
    out: dict[str, list[float]] = {name: [] for name in dets}
    for det in dets.values():
        det.detect(FrameInput(frames[0]))  # warm-up
    for rgb in frames:
        for name, det in dets.items():
            t = time.perf_counter()
            det.detect(FrameInput(rgb))
            out[name].append((time.perf_counter() - t) * 1e3)
    return out


def tfjs_errors(det: CenterNetDetector) -> dict[str, float | int | None]:
    """Largest differences from the TF.js fixtures (see the module doc); None where TF.js has no reference."""
    keys = ("row_box_err", "row_score_err", "det_box_err", "det_score_err", "kp_err", "missed")
    if det.size != 512:
        return dict.fromkeys(keys)
    err: dict[str, float | int] = dict.fromkeys(keys, 0.0)
    err["missed"] = 0
    torch.set_num_threads(1)
    for fix in load_fixtures():
        wanted = (DETECTIONS, KEYPOINTS) if "kp_max" in fix.ref else (DETECTIONS,)
        got = centernet_outputs(det.model, fix.rgb, wanted)
        rows, ref = got[DETECTIONS][0], fix.ref["detections"]
        err["row_box_err"] = max(err["row_box_err"], float(np.abs(rows[:, :4] - ref[:, :4]).max()))
        err["row_score_err"] = max(err["row_score_err"], float(np.abs(rows[:, 4] - ref[:, 4]).max()))
        if KEYPOINTS in got:
            kp = got[KEYPOINTS][0]
            err["kp_err"] = max(err["kp_err"], float(np.abs(kp.max(axis=-1) - fix.ref["kp_max"]).max()),
                                float(np.abs(kp.reshape(-1)[fix.ref["kp_idx"]] - fix.ref["kp_val"]).max()))
        for r in ref[ref[:, 4] >= det.threshold]:
            same = rows[rows[:, 5] == r[5]]
            if len(same) == 0:
                err["missed"] += 1
                continue
            d = np.abs(same[:, :4] - r[:4]).max(axis=1)
            i = int(np.argmin(d))
            err["det_box_err"] = max(err["det_box_err"], float(d[i]))
            err["det_score_err"] = max(err["det_score_err"], float(abs(same[i, 4] - r[4])))
    return err


def pooled_scores(det: CenterNetDetector, samples: Sequence, labels: dict[str, str], categories: Sequence[str]
                  ) -> tuple[float, float]:
    """(recall, precision) over all `categories` of the renders together (bench.perception_set rules)."""
    torch.set_num_threads(1)
    scores = {c: CategoryScore() for c in categories}
    for s in samples:
        d = det.detect(FrameInput(s.frame.rgb))
        keep = [i for i, lab in enumerate(d.labels) if lab in labels]
        d = d.select(keep)
        d = Detections(d.boxes, d.scores, [labels[lab] for lab in d.labels])
        for c in categories:
            score(d, s.truth, c, scores[c])
    tp = sum(s.true_pos for s in scores.values())
    fp = sum(s.false_pos for s in scores.values())
    truths = sum(s.truths for s in scores.values())
    return (tp / truths if truths else float("nan")), (tp / (tp + fp) if tp + fp else float("nan"))


def variant_results(frames: Sequence[np.ndarray], samples: Sequence, labels: dict[str, str],
                    categories: Sequence[str], runners: Sequence[str] | None = None,
                    threads: Sequence[int] = (1, 2)) -> list[dict]:
    """One `detector.variant` result per runner and thread count (the contract's units in the keys);
    by default every preset this CPU can run (no bf16 ones where oneDNN has no bf16 convolutions)."""
    if runners is None:
        runners = [r for r, (variant, _) in RUNNERS.items() if variant != "bf16" or bf16_convolutions()]
    dets = {name: CenterNetDetector(runner=name) for name in runners}
    probe = {t: {} for t in threads}
    timings = {}
    for t in threads:
        torch.set_num_threads(t)
        probe[t] = {"float32": matmul_gflops(torch.float32), "bfloat16": matmul_gflops(torch.bfloat16)}
        timings[t] = time_interleaved(dets, frames, t)
    quality = {}
    for name, det in dets.items():
        recall, precision = pooled_scores(det, samples, labels, categories)
        quality[name] = {"recall": recall, "precision": precision, **tfjs_errors(det)}
    out = []
    for t in threads:
        base = float(np.median(timings[t]["reference"])) if "reference" in timings[t] else float("nan")
        for name in dets:
            variant, size = RUNNERS[name]
            dtype = "bfloat16" if variant == "bf16" else "float32"
            p50 = float(np.median(timings[t][name]))
            gflop = centernet_gflop(size)
            achieved = gflop / (p50 / 1e3)
            ref_q = quality.get("fast", quality.get("reference", {}))
            out.append({"name": "detector.variant", "runner": name, "variant": variant, "dtype": dtype,
                        "input": f"{size}x{size}", "threads": t, "p50_ms": p50,
                        "p95_ms": float(np.percentile(timings[t][name], 95)), "frames": len(timings[t][name]),
                        "speedup_vs_reference": base / p50, "gflop": gflop, "achieved_gflops": achieved,
                        "matmul_gflops": probe[t][dtype], "hw_ratio": achieved / probe[t][dtype],
                        **quality[name],
                        "recall_delta_vs_fp32": quality[name]["recall"] - ref_q.get("recall", float("nan")),
                        "precision_delta_vs_fp32": quality[name]["precision"] - ref_q.get("precision", float("nan"))})
    return out
