"""Stage results in the run folder: the hook's files merged into `summary.json`, and their table.

A stage calls `ctx.write_results(fields, columns, warnings)`, which writes `RUN/results/<stage>.json`.
At the end of a run the supervisor merges every such file into `summary.json`: the fields at the
top level (a later stage's field of the same name wins, in stage-name order), `columns` (what to
print of them) and `warnings`. `python -m pipeline run` prints what the summary declares, whatever
the graph: the runtime knows no robot.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pipeline.textable import table


def merge_results(run_dir: Path) -> dict[str, Any]:
    fields: dict[str, Any] = {}
    columns: list[dict[str, str]] = []
    warnings: list[str] = []
    folder = run_dir / "results"
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        try:
            doc = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            warnings.append(f"{path.name}: unreadable results file, left out")
            continue
        fields.update(doc.get("fields", {}))
        columns += [c for c in doc.get("columns", []) if c not in columns]
        warnings += doc.get("warnings", [])
    return {**fields, "columns": columns, "warnings": warnings}


def format_results(summary: dict[str, Any]) -> str | None:
    """The one-row table of the figures the summary's `columns` name (None if it names none)."""
    cols = [(c["key"], c["header"], c.get("format", "")) for c in summary.get("columns", [])
            if summary.get(c["key"]) is not None]
    return table([summary], cols) if cols else None
