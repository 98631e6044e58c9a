"""Per-stage profile from trace spans (contract shape of profile.json) and the Chrome trace export.

Blind gap: the time between consecutive distinct input frames a stage processed, measured on the
frames' own stamps. It is what the stage never saw: a detector whose gaps are 600 ms was blind to
everything the camera showed in between, whatever rate the camera ran at.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.internal import FLAG_BUDGET_MISS, SPAN_FIELDS
from pipeline.textable import table

COL = {name: i for i, name in enumerate(SPAN_FIELDS)}
GAP_BINS_MS = [0, 10, 20, 35, 50, 70, 100, 150, 200, 300, 500, 1000, 2000, 5000, float("inf")]


def _pct(values: np.ndarray, qs: tuple[float, ...]) -> list[float | None]:
    if values.size == 0:
        return [None] * len(qs)
    return [round(float(v), 3) for v in np.percentile(values, qs)]


def blind_gaps_ms(spans: np.ndarray) -> np.ndarray:
    """Gaps between the stamps of consecutive distinct input frames, in processing order."""
    if spans.size == 0:
        return np.zeros(0)
    seq, stamp = spans[:, COL["in_seq"]], spans[:, COL["in_stamp_ns"]]
    keep = seq > 0
    seq, stamp = seq[keep], stamp[keep]
    if seq.size < 2:
        return np.zeros(0)
    distinct = np.concatenate([[True], seq[1:] != seq[:-1]])
    stamps = stamp[distinct]
    return np.diff(stamps) / 1e6


def achieved_hz(spans: np.ndarray) -> float | None:
    if spans.shape[0] < 2:
        return None
    starts = spans[:, COL["start_ns"]]
    span_s = (starts.max() - starts.min()) / 1e9
    return round((spans.shape[0] - 1) / span_s, 3) if span_s > 0 else None


def stage_profile(spans: np.ndarray, target_hz: float | None, status: dict[str, Any],
                  restarts: int) -> dict[str, Any]:
    lat = (spans[:, COL["end_ns"]] - spans[:, COL["start_ns"]]) / 1e6 if spans.size else np.zeros(0)
    p50, p95, p99 = _pct(lat, (50, 95, 99))
    gaps = blind_gaps_ms(spans)
    g50, g95 = _pct(gaps, (50, 95))
    counts, _ = np.histogram(gaps, bins=GAP_BINS_MS)
    return {
        "target_hz": target_hz,
        "achieved_hz": achieved_hz(spans),
        "steps": int(spans.shape[0]),
        "latency_ms": {"p50": p50, "p95": p95, "p99": p99,
                       "max": round(float(lat.max()), 3) if lat.size else None},
        "budget_misses": int(np.count_nonzero(spans[:, COL["flags"]] & FLAG_BUDGET_MISS)) if spans.size else 0,
        "missed_ticks": int(spans[:, COL["missed_before"]].sum()) if spans.size else 0,
        "drops": int(status.get("drops", 0)),
        "torn_inputs": int(status.get("torn_inputs", 0)),
        "bad_inputs": int(status.get("bad_inputs", 0)),
        "publish_timeouts": int(status.get("publish_timeouts", 0)),
        "restarts": restarts,
        "blind_gap_ms": {"p50": g50, "p95": g95, "max": round(float(gaps.max()), 3) if gaps.size else None},
        "blind_gap_hist": {"edges_ms": [*GAP_BINS_MS[:-1], "inf"], "counts": counts.tolist()},
    }


def chrome_trace(spans_by_stage: dict[str, np.ndarray], t0_ns: int) -> dict[str, Any]:
    """Chrome trace event format (opens in Perfetto): one thread per stage, one event per step."""
    events: list[dict[str, Any]] = [{"name": "process_name", "ph": "M", "pid": 1, "args": {"name": "rtnav"}}]
    for tid, (stage, spans) in enumerate(spans_by_stage.items(), start=1):
        events.append({"name": "thread_name", "ph": "M", "pid": 1, "tid": tid, "args": {"name": stage}})
        for row in spans:
            start, end = int(row[COL["start_ns"]]), int(row[COL["end_ns"]])
            events.append({
                "name": stage, "ph": "X", "pid": 1, "tid": tid, "ts": (start - t0_ns) / 1e3,
                "dur": (end - start) / 1e3,
                "args": {"in_seq": int(row[COL["in_seq"]]), "out_seq": int(row[COL["out_seq"]]),
                         "input_age_ms": round((start - int(row[COL["in_stamp_ns"]])) / 1e6, 3)
                         if row[COL["in_stamp_ns"]] else None,
                         "budget_miss": bool(row[COL["flags"]] & FLAG_BUDGET_MISS),
                         "gen": int(row[COL["gen"]])}})
    return {"traceEvents": events, "displayTimeUnit": "ms"}


def format_table(profile: dict[str, Any]) -> str:
    rows = []
    for name, p in profile["stages"].items():
        rows.append({"stage": name, "target": p["target_hz"], "achieved": p["achieved_hz"],
                     "p50": p["latency_ms"]["p50"], "p99": p["latency_ms"]["p99"], "max": p["latency_ms"]["max"],
                     "miss": p["budget_misses"], "ticks": p["missed_ticks"], "drops": p["drops"],
                     "restarts": p["restarts"], "gap50": p["blind_gap_ms"]["p50"],
                     "gap95": p["blind_gap_ms"]["p95"], "gapmax": p["blind_gap_ms"]["max"]})
    return table(rows, [("stage", "stage", ""), ("target", "target Hz", ".1f"), ("achieved", "achieved Hz", ".1f"),
                        ("p50", "p50 ms", ".2f"), ("p99", "p99 ms", ".2f"), ("max", "max ms", ".2f"),
                        ("miss", "budget misses", "d"), ("ticks", "missed ticks", "d"), ("drops", "drops", "d"),
                        ("restarts", "restarts", "d"), ("gap50", "gap p50 ms", ".1f"),
                        ("gap95", "gap p95 ms", ".1f"), ("gapmax", "gap max ms", ".1f")])
