"""Stage results in the run folder: the hook's files merged into `summary.json`, and their table;
per-item records (`ctx.write_record`) joined by key into one file per table.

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


def merge_records(run_dir: Path) -> list[str]:
    """Join every stage's rows of each table (`records/<table>/<stage>.jsonl`) by key into
    `<table>.jsonl`, in key order; a later row of the same stage and key replaces the earlier (a
    restarted stage reports again). Returns the tables written."""
    written = []
    root = run_dir / "records"
    for folder in sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else []:
        rows: dict[Any, dict[str, Any]] = {}
        for path in sorted(folder.glob("*.jsonl")):
            for line in path.read_text().splitlines():
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a line cut short by a killed stage
                key = row.pop("key", None)
                rows.setdefault(key, {}).update(row)
        keys = sorted(rows, key=lambda k: (isinstance(k, str), k))
        tmp = run_dir / f".{folder.name}.jsonl.tmp"
        tmp.write_text("".join(json.dumps(rows[k]) + "\n" for k in keys))
        tmp.replace(run_dir / f"{folder.name}.jsonl")
        written.append(folder.name)
    return written


def format_results(summary: dict[str, Any]) -> str | None:
    """The one-row table of the figures the summary's `columns` name (None if it names none)."""
    cols = [(c["key"], c["header"], c.get("format", "")) for c in summary.get("columns", [])
            if summary.get(c["key"]) is not None]
    return table([summary], cols) if cols else None
