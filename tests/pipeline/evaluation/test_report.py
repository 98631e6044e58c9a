"""report.md, table.json and the figures from hand-made eval folders; the `report` verb."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.cli import main
from pipeline.evaluation.report import write_report
from tests.pipeline.evaluation.builders import cell, row, write_eval, write_run

FIGURES = ("time_breakdown", "blind_gaps", "sr_budget", "per_category")


def _eval(out: Path) -> None:
    rt = [row(i, success=i < 3, sct=0.5 if i < 3 else 0.0, spl=0.6, completion_s=40.0 * (i + 1),
              category="bed" if i % 2 else "chair") for i in range(4)]
    seq = [row(i, success=i < 2, sct=0.2 if i < 2 else 0.0, spl=0.3, fps=0.5, completion_s=200.0) for i in range(4)]
    write_eval(out, {"rtnav": {"real": rt}, "seq": {"sync": seq, "real": seq[:3]}}, declared={"rtnav": ["real"]})


def test_report_from_folders(tmp_path: Path) -> None:
    _eval(tmp_path)
    write_run(cell(tmp_path, "broken", "real"), "r0000", [], state="failed")  # every run failed: no episode
    paths = write_report([tmp_path], tmp_path, seed=0)
    t = json.loads(paths["table"].read_text())
    assert t["agents"]["rtnav"]["sync"] is None and t["agents"]["seq"]["real"]["episodes"] == 3
    md = paths["report"].read_text()
    table_one = next(s for s in md.splitlines() if s.startswith("| rtnav |")).split(" | ")
    assert table_one[1] == "-/4" and table_one[2] == "-"  # no sync row for the real-only agent
    assert table_one[3].startswith("75.0 (")  # SR real in percent with its interval
    assert "| rtnav/seq | real | 3 |" in md
    assert "| broken | -/0 | - | - | - |" in md and "/broken |" not in md  # no pair without common episodes
    assert "commit abc1234, machine test machine" in md
    for name in FIGURES:
        assert (tmp_path / f"{name}.png").stat().st_size > 1000
    budget = json.loads((tmp_path / "sr_budget.json").read_text())
    sr = dict(zip(budget["budgets_s"], budget["sr"]["rtnav real"], strict=True))
    assert (sr[0], sr[40], sr[80], sr[120], sr[500]) == (0.0, 0.25, 0.5, 0.75, 0.75)
    cats = json.loads((tmp_path / "per_category.json").read_text())["rtnav real"]
    assert cats == {"bed": {"episodes": 2, "sr": 0.5}, "chair": {"episodes": 2, "sr": 1.0}}
    assert json.loads((tmp_path / "end_reasons.json").read_text())["seq sync"] == {"stop: found": 2, "timeout": 2}
    gaps = json.loads((tmp_path / "blind_gaps.json").read_text())
    assert sum(gaps["rtnav real"]["counts"]) == 9


def test_report_verb_side_by_side(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    _eval(a)
    _eval(b)
    assert main(["report", str(a), str(b)]) == 2
    assert "give --out FOLDER" in capsys.readouterr().err
    assert main(["report", str(a), str(b), "--out", str(tmp_path / "both")]) == 0
    t = json.loads((tmp_path / "both" / "table.json").read_text())
    assert list(t["agents"]) == ["rtnav", "seq", "rtnav@b", "seq@b"]
    assert main(["report", str(tmp_path / "nope")]) == 2
