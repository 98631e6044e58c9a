"""Finished runs side by side: SR, SPL, SCT, the VLM's answers used and expired, end reasons.

    python -m tools.runs_table docs/results/lockstep-vlm-300 docs/results/lockstep-vlm-1000 --label vlm

`--label STAGE` heads each row with that stage's latency model from the run's `lockstep.json` (what a
latency sweep varies); otherwise the row is the folder's name.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

from pipeline.errors import UserError
from pipeline.textable import table


def run_row(run: Path, label_stage: str | None) -> dict:
    try:
        summary = json.loads((run / "summary.json").read_text())
        episodes = [json.loads(line) for line in (run / "episodes.jsonl").read_text().splitlines() if line.strip()]
    except (OSError, json.JSONDecodeError) as exc:
        raise UserError(f"{run}: not a finished run folder ({exc})") from None
    label = run.name
    if label_stage is not None and (run / "lockstep.json").exists():
        label = json.dumps(json.loads((run / "lockstep.json").read_text())["latency"].get(label_stage))
    answered = sum(sum(e.get("vlm_calls", {}).values()) for e in episodes)
    errors = sum(sum(e.get("vlm_errors", {}).values()) for e in episodes)
    ends = Counter(e.get("end_reason", "?") for e in episodes)
    return {"run": label, "episodes": len(episodes), "sr": summary.get("success_rate"), "spl": summary.get("spl"),
            "sct": summary.get("sct"), "used": answered - errors,
            "expired": sum(e.get("vlm_expired", 0) for e in episodes),
            "ends": ", ".join(f"{k} x{v}" for k, v in sorted(ends.items()))}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.runs_table", description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--label", metavar="STAGE", help="head each row with this stage's latency model")
    args = p.parse_args(argv)
    try:
        rows = [run_row(r, args.label) for r in args.runs]
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(table(rows, [("run", "run", ""), ("episodes", "episodes", "d"), ("sr", "SR", ".3f"), ("spl", "SPL", ".3f"),
                       ("sct", "SCT", ".3f"), ("used", "VLM answers used", "d"), ("expired", "expired", "d"),
                       ("ends", "end reasons", "")]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
