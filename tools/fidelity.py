"""How closely a lockstep replay follows the real runs it replays (issue 22's fidelity target).

    python -m tools.fidelity LOCKSTEP_RUN REAL_RUN [REAL_RUN ...]

LOCKSTEP_RUN ran with `--latency-from` the first REAL_RUN (the same episodes). Printed: each stage's
achieved rate in the replay against the replayed run (target: within 5%), the detector's blind-gap
p50 and p95 (within 10%), and SR and SCT of the replay against the spread (min to max) of the real runs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from pipeline.errors import UserError
from pipeline.textable import table

RATE_TOLERANCE = 0.05
GAP_TOLERANCE = 0.10


def _load(run: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    try:
        return (json.loads((run / "profile.json").read_text())["stages"],
                json.loads((run / "summary.json").read_text()))
    except (OSError, json.JSONDecodeError, KeyError) as exc:
        raise UserError(f"{run}: not a finished run folder ({exc})") from None


def _rel(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b == 0 else a / b - 1


def _row(figure: str, got: float | None, want: float | None, tolerance: float) -> dict[str, Any]:
    d = _rel(got, want)
    return {"figure": figure, "replay": got, "real": None if want is None else f"{want:g}", "diff": d,
            "within": None if d is None else abs(d) <= tolerance}


def compare(replay: Path, reals: list[Path], detector: str = "detector") -> list[dict[str, Any]]:
    """One row per figure: the replay's value, the replayed run's, the relative difference, the target met."""
    prof, summ = _load(replay)
    real = [_load(r) for r in reals]
    ref_prof = real[0][0]
    rows = []
    for stage, p in prof.items():
        got, want = p.get("achieved_hz"), ref_prof.get(stage, {}).get("achieved_hz")
        rows.append(_row(f"{stage} rate (Hz)", got, want, RATE_TOLERANCE))
    for q in ("p50", "p95"):
        got = prof.get(detector, {}).get("blind_gap_ms", {}).get(q)
        want = ref_prof.get(detector, {}).get("blind_gap_ms", {}).get(q)
        rows.append(_row(f"{detector} blind gap {q} (ms)", got, want, GAP_TOLERANCE))
    for key in ("success_rate", "sct"):
        vals = [s.get(key) for _, s in real if s.get(key) is not None]
        got = summ.get(key)
        lo, hi = (min(vals), max(vals)) if vals else (None, None)
        rows.append({"figure": key, "replay": got, "real": f"{lo:g}..{hi:g}" if vals else None, "diff": None,
                     "within": None if got is None or lo is None else lo <= got <= hi})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.fidelity", description=__doc__.splitlines()[0])
    p.add_argument("replay")
    p.add_argument("real", nargs="+")
    p.add_argument("--detector", default="detector", help="the stage whose blind gaps are compared")
    args = p.parse_args(argv)
    try:
        rows = compare(Path(args.replay), [Path(r) for r in args.real], args.detector)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    shown = [{**r, "diff": None if r["diff"] is None else f"{100 * r['diff']:+.1f}%",
              "within": {True: "yes", False: "NO", None: "-"}[r["within"]],
              "replay": r["replay"] if r["replay"] is None else f"{r['replay']:g}", "real": r["real"]}
             for r in rows]
    print(table(shown, [("figure", "figure", ""), ("replay", "replay", ""), ("real", "real", ""),
                        ("diff", "diff", ""), ("within", "within target", "")]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
