"""report.md, table.json and the figures of one or more eval folders (side by side).

The report: Table I in the seed paper's layout (per agent SR, SPL, DTG in sync and real and their
difference, SCT in real both ways; percent, 95% intervals), the pairs of agents on the same
episodes, the time breakdown, the detection figures and blind gaps, SR against the time budget, and
per-category SR with the end reasons; under them the machine, commit and command each ran with.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

from pipeline.evaluation import plots
from pipeline.evaluation.records import CellRecords, read_eval, read_json_or_none
from pipeline.evaluation.sweep import sweep_section
from pipeline.evaluation.table import build_table
from pipeline.runfolder import write_json

BUDGETS_S = list(range(0, 501, 10))
DASH = "-"
Cells = dict[str, dict[str, CellRecords | None]]


def gather(dirs: list[Path]) -> tuple[Cells, list[dict[str, Any]], dict[str, dict[str, Any]]]:
    """The cells of every folder, their provenance, and the sweep's points among them (cell name ->
    agent, field, value); an agent name met again in a later folder becomes NAME@FOLDER."""
    cells: Cells = {}
    metas = []
    points: dict[str, dict[str, Any]] = {}
    for d in dirs:
        meta = read_json_or_none(d / "eval.json") or {}
        metas.append({"folder": str(d), **{k: meta.get(k) for k in ("machine", "commit", "command", "clock",
                                                                       "episodes_file", "seed")}})
        declared = meta.get("agents", {}) if isinstance(meta, dict) else {}
        for name, modes in read_eval(d).items():
            key = name if name not in cells else f"{name}@{d.name}"
            cells[key] = modes
            point = declared.get(name, {}).get("sweep") if isinstance(declared.get(name), dict) else None
            if isinstance(point, dict):
                points[key] = point
    modes = list(dict.fromkeys(m for v in cells.values() for m in v))
    return {n: {m: v.get(m) for m in modes} for n, v in cells.items()}, metas, points


def _pct(f: dict[str, Any] | None, scale: float = 100.0, digits: int = 1) -> str:
    if not f or f.get("value") is None:
        return DASH
    lo, hi = f["ci95"]
    body = f"{f['value'] * scale:.{digits}f}"
    return body if lo is None else f"{body} ({lo * scale:.{digits}f} to {hi * scale:.{digits}f})"


def _cell(t: dict[str, Any], agent: str, mode: str) -> dict[str, Any] | None:
    return t["agents"].get(agent, {}).get(mode)


def table_one(t: dict[str, Any]) -> list[str]:
    head = ["agent", "episodes sync/real", "SR sync", "SR real", "SR diff", "SPL sync", "SPL real", "SPL diff",
            "DTG sync m", "DTG real m", "DTG diff m", "SCT real", "SCT real, turn-aware t*"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, a in t["agents"].items():
        s, r, d = a.get("sync"), a.get("real"), a.get("real_minus_sync") or {}

        def g(c: dict[str, Any] | None, k: str) -> dict[str, Any] | None:
            return None if c is None else c[k]
        lines.append("| " + " | ".join([
            name, f"{s['episodes'] if s else DASH}/{r['episodes'] if r else DASH}",
            _pct(g(s, "success_rate")), _pct(g(r, "success_rate")), _pct(d.get("sr_diff")),
            _pct(g(s, "spl")), _pct(g(r, "spl")), _pct(d.get("spl_diff")),
            _pct(g(s, "dtg"), 1, 2), _pct(g(r, "dtg"), 1, 2), _pct(d.get("dtg_diff"), 1, 2),
            _pct(g(r, "sct")), _pct(g(r, "sct_turn_aware"))]) + " |")
    return lines


def pairs_table(t: dict[str, Any]) -> list[str]:
    head = ["A/B", "mode", "episodes", "SR diff A-B", "SPL diff A-B", "SCT ratio A/B", "SCT turn-aware ratio",
            "detection fps ratio"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for pair, by_mode in t["pairs"].items():
        for mode, p in by_mode.items():
            lines.append("| " + " | ".join([pair, mode, str(p["episodes"]), _pct(p["sr_diff"]), _pct(p["spl_diff"]),
                                            _pct(p["sct_ratio"], 1, 2), _pct(p["sct_turn_aware_ratio"], 1, 2),
                                            _pct(p["detection_fps_ratio"], 1, 2)]) + " |")
    return lines


def per_cell_table(t: dict[str, Any], columns: list[tuple[str, str, float, int]]) -> list[str]:
    lines = ["| agent | mode | " + " | ".join(h for _, h, _, _ in columns) + " |", "|" + "---|" * (2 + len(columns))]
    for name, a in t["agents"].items():
        for mode, c in a.items():
            if mode == "real_minus_sync" or c is None:
                continue
            lines.append(f"| {name} | {mode} | " + " | ".join(_pct(c[k], s, dg) for k, _, s, dg in columns) + " |")
    return lines


def figures(cells: Cells, t: dict[str, Any]) -> dict[str, Any]:
    """The data behind each plot, keyed `agent mode`."""
    live = {f"{n} {m}": c for n, modes in cells.items() for m, c in modes.items() if c is not None}
    breakdown = {k: {p: _cell(t, k.rsplit(" ", 1)[0], k.rsplit(" ", 1)[1])[p]["value"]
                     for p in ("drive_s", "turn_s", "idle_s", "stationary_s", "completion_s")} for k in live}
    gaps = {k: c.gap_hist for k, c in live.items()}
    sr = {k: [sum(bool(r.get("success")) and float(r.get("completion_s", 0)) <= b for r in c.rows) / len(c.rows)
              if c.rows else None for b in BUDGETS_S] for k, c in live.items()}
    per_cat: dict[str, dict[str, dict[str, float | int]]] = {}
    reasons: dict[str, dict[str, int]] = {}
    for k, c in live.items():
        cats: dict[str, list[bool]] = {}
        for r in c.rows:
            cats.setdefault(str(r.get("object_category")), []).append(bool(r.get("success")))
        per_cat[k] = {cat: {"episodes": len(v), "sr": sum(v) / len(v)} for cat, v in sorted(cats.items())}
        reasons[k] = dict(Counter(str(r.get("end_reason") or "?") for r in c.rows).most_common())
    return {"time_breakdown": breakdown, "blind_gaps": gaps, "sr_budget": {"budgets_s": BUDGETS_S, "sr": sr},
            "per_category": per_cat, "end_reasons": reasons}


def sweep_png(s: dict[str, Any]) -> str:
    return f"sweep_{s['label']}.png"


def sweep_lines(sweeps: dict[str, Any]) -> list[str]:
    """Per swept field: SR and SCT at each value, sync and real side by side, and the PNG."""
    out: list[str] = []
    for field, s in sweeps.items():
        modes = [m for m in ("sync", "real") if any(m in a for a in s["agents"].values())]
        head = ["agent", s["label"], *[f"{k} {m}" for k in ("episodes", "SR", "SCT") for m in modes]]
        if len(modes) == 2:
            head += ["SR real - sync", "SCT real - sync"]
        out += ["", f"## SR and SCT against `{field}`", "",
                f"Each agent run at each value of `{field}` (as `--set {field}=V`; its folders `NAME@{s['label']}=V`"
                "), percent with 95% intervals; the difference paired on the episodes both modes finished.", "",
                "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for agent, by_mode in s["agents"].items():
            for v in s["values"]:
                at = {m: next((e for e in by_mode.get(m, []) if e["value"] == v), None)
                      for m in (*modes, "real_minus_sync")}
                if not any(at.values()):
                    continue
                cells = [agent, v]
                cells += [str(at[m]["episodes"]) if at[m] else DASH for m in modes]
                cells += [_pct(at[m]["success_rate"]) if at[m] else DASH for m in modes]
                cells += [_pct(at[m]["sct"]) if at[m] else DASH for m in modes]
                if len(modes) == 2:
                    d = at["real_minus_sync"]
                    cells += [_pct(d["sr_diff"]) if d else DASH, _pct(d["sct_diff"]) if d else DASH]
                out.append("| " + " | ".join(cells) + " |")
        out += ["", f"![SR and SCT against {s['label']}]({sweep_png(s)})"]
    return out


def _provenance(metas: list[dict[str, Any]]) -> list[str]:
    out = []
    for m in metas:
        cmd = " ".join(m["command"]) if isinstance(m.get("command"), list) else DASH
        out.append(f"- `{m['folder']}`: commit {m.get('commit') or DASH}, machine {m.get('machine') or DASH}, "
                   f"real mode's clock {m.get('clock') or DASH}, episodes `{m.get('episodes_file') or DASH}`; "
                   f"command: `{cmd}`")
    return out


def _notes(cells: Cells) -> list[str]:
    notes = []
    for n, modes in cells.items():
        for m, c in modes.items():
            if c is None:
                continue
            if len(c.hashes) > 1:
                notes.append(f"{n} {m}: runs of {len(c.hashes)} graph hashes ({', '.join(c.hashes)}): an eval "
                             "rerun moves the older ones to superseded/")
            if c.duplicates:
                notes.append(f"{n} {m}: {c.duplicates} episodes recorded twice; the first run's row is used")
            commits = sorted({str(k.get("commit")) for k in c.markers if k.get("commit")})
            if len(commits) > 1:
                counts = {x: sum(k.get("commit") == x for k in c.markers) for x in commits}
                notes.append(f"{n} {m}: its runs ran at {len(commits)} commits: "
                             + ", ".join(f"{x} ({k} runs)" for x, k in counts.items()))
            if c.outside:
                notes.append(f"{n} {m}: {c.outside} finished episodes in the folder are outside the latest eval's "
                             "episodes (an earlier --first/--limit): left out")
    return notes


def render(t: dict[str, Any], figs: dict[str, Any], metas: list[dict[str, Any]], cells: Cells) -> str:
    reasons = figs["end_reasons"]
    cats = figs["per_category"]
    lines = ["# Evaluation", "", "Percent like the seed paper's Table I (DTG in metres), each with its 95% interval "
             "in parentheses: Wilson for SR, the bootstrap for the means, the paired bootstrap for a difference "
             "(real - sync on the episodes both modes finished) or a ratio. \"-\": a mode the agent does not have "
             "(or no episode finished).", "", "## Table I", "", *table_one(t), "",
             "## Agents on the same episodes", "", *pairs_table(t), "",
             "## Time breakdown (mean seconds per episode)", "",
             "drive: forward; turn: in place; idle: no motion commanded (the sim's `idle_s`; the three add up "
             "to the episode); stationary: the pose did not change, the paper's idle (it also counts a robot "
             "pushing against a wall; \"-\" for runs from before the sim counted it).", "",
             *per_cell_table(t, [("drive_s", "drive s", 1, 1), ("turn_s", "turn s", 1, 1), ("idle_s", "idle s", 1, 1),
                                 ("stationary_s", "stationary s", 1, 1), ("completion_s", "completion s", 1, 1)]), "",
             "![time breakdown](time_breakdown.png)", "",
             "## Detection", "",
             "Frames the detector processed per second of the episode's own time (`detector_frames` / "
             "`completion_s`: sim seconds in sync, the clock's in real), per discrete action (the sim's "
             "`actions`: \"-\" for an agent that drives by velocities, or a run from before the sim counted them), "
             "and the p95 of the detector's "
             "blind gap (ms between distinct frames).", "",
             *per_cell_table(t, [("detection_fps", "frames/s", 1, 2), ("detections_per_action", "frames/action", 1, 2),
                                 ("blind_gap_p95_ms", "blind gap p95 ms", 1, 0)]), "",
             "![blind gaps](blind_gaps.png)", "",
             "## SR against the time budget", "",
             "From the same runs (500 s budget): an episode counts as a success within budget b if it succeeded "
             "with a completion time of at most b.", "", "![SR against the time budget](sr_budget.png)", "",
             "## Per category and end reasons", "", "| agent mode | category | episodes | SR |", "|---|---|---|---|"]
    lines += [f"| {k} | {cat} | {v['episodes']} | {100 * v['sr']:.1f} |"
              for k, c in cats.items() for cat, v in c.items()]
    lines += ["", "![SR per category](per_category.png)", "", "| agent mode | end reasons |", "|---|---|"]
    lines += [f"| {k} | {', '.join(f'{r}: {n}' for r, n in v.items())} |" for k, v in reasons.items()]
    lines += sweep_lines(t.get("sweeps", {}))
    lines += ["", "## Where it ran", "", *_provenance(metas)]
    notes = _notes(cells)
    if notes:
        lines += ["", "## Notes", "", *[f"- {n}" for n in notes]]
    return "\n".join(lines) + "\n"


def write_report(dirs: list[Path], out: Path, seed: int) -> dict[str, Path]:
    cells, metas, points = gather(dirs)
    out.mkdir(parents=True, exist_ok=True)
    t = build_table(cells, seed, {"folders": metas})
    t["sweeps"] = sweep_section(points, t["agents"])
    write_json(out / "table.json", t)
    for field, s in t["sweeps"].items():
        plots.plot_sweep(field, s, out / sweep_png(s))
    figs = figures(cells, t)
    plots.plot_time_breakdown(figs["time_breakdown"], out / "time_breakdown.png")
    plots.plot_blind_gaps(figs["blind_gaps"], out / "blind_gaps.png")
    plots.plot_sr_budget(figs["sr_budget"], out / "sr_budget.png")
    plots.plot_per_category(figs["per_category"], out / "per_category.png")
    write_json(out / "end_reasons.json", figs["end_reasons"])
    (out / "report.md").write_text(render(t, figs, metas, cells))
    return {"table": out / "table.json", "report": out / "report.md"}
