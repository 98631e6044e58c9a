"""table.json from hand-made run folders: per cell, per mode pair, per agent pair, interrupted runs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.evaluation.records import read_cell, read_eval
from pipeline.evaluation.report import write_report
from pipeline.evaluation.statistics import wilson
from pipeline.evaluation.table import build_table
from tests.pipeline.evaluation.builders import cell, row, write_eval, write_run


def test_cells_and_pairs(tmp_path: Path) -> None:
    rt = [row(i, success=i < 3, sct=0.5 if i < 3 else 0.0, spl=0.6 if i < 3 else 0.0, fps=8.0) for i in range(4)]
    seq_real = [row(i, success=i < 2, sct=0.25 if i < 2 else 0.0, fps=0.5) for i in range(5)]  # 0-4: one more
    seq_sync = [row(i, success=i < 3, sct=0.4 if i < 3 else 0.0, fps=1.0) for i in range(5)]
    write_eval(tmp_path, {"rtnav": {"real": rt}, "seq": {"sync": seq_sync, "real": seq_real}},
               declared={"rtnav": ["real"]})
    cells = read_eval(tmp_path)
    assert cells["rtnav"]["sync"] is None  # declared real-only: "-" in the report
    t = build_table(cells, seed=0)
    a = t["agents"]["rtnav"]["real"]
    assert a["episodes"] == 4
    w = wilson(3, 4)
    assert a["success_rate"]["value"] == 0.75 and a["success_rate"]["ci95"] == [round(w.lo, 6), round(w.hi, 6)]
    assert a["sct"]["value"] == pytest.approx(0.375) and a["sct"]["ci95"][0] <= 0.375 <= a["sct"]["ci95"][1]
    assert a["detection_fps"]["value"] == 8.0 and a["drive_s"]["value"] == 60.0 and a["idle_s"]["n"] == 4
    assert a["stationary_s"]["value"] == 12.0
    assert a["detections_per_action"]["value"] is None  # the sim records no `actions`
    assert t["agents"]["rtnav"]["sync"] is None and "real_minus_sync" not in t["agents"]["rtnav"]
    # seq's own drop from sync to real, paired on its 5 episodes
    d = t["agents"]["seq"]["real_minus_sync"]
    assert d["episodes"] == 5 and d["sr_diff"]["value"] == pytest.approx(-0.2)
    # rtnav against seq on the 4 episodes both finished (seq's fifth is left out)
    p = t["pairs"]["rtnav/seq"]
    assert list(p) == ["real"] and p["real"]["episodes"] == 4
    assert p["real"]["sr_diff"]["value"] == pytest.approx(0.25)
    assert p["real"]["sct_ratio"]["value"] == pytest.approx(0.375 / 0.125)
    assert p["real"]["detection_fps_ratio"]["value"] == pytest.approx(16.0)
    lo, hi = p["real"]["sct_ratio"]["ci95"]
    assert lo <= 3.0 <= hi
    assert build_table(read_eval(tmp_path), seed=0) == t  # seeded: the same table from the same records


def test_interrupted_run_keeps_its_finished_episodes(tmp_path: Path) -> None:
    c = cell(tmp_path)
    write_run(c, "r0000", [row(0, True, sct=0.5), row(1, False)], merged=False, state="interrupted")
    write_run(c, "r0002", [row(2, True, sct=0.3), row(1, True)])  # episode 1 again: the first run's row wins
    got = read_cell(c.folder, "a", "real")
    assert [r["episode_id"] for r in got.rows] == ["0-0", "0-1", "0-2"]
    assert got.duplicates == 1 and got.rows[1]["success"] is False
    assert got.rows[0]["detection_fps"] == 5.0  # joined from the detector's records
    assert got.gap_hist is not None and sum(got.gap_hist["counts"]) == 9  # only the finished run has a profile


def test_the_table_counts_the_latest_evals_episodes_only(tmp_path: Path) -> None:
    """A folder that once ran 4 episodes, then an eval of the first 3 into it: the 4th is left out (its
    run whole, blind gaps too), and the report says so."""
    c = cell(tmp_path, "a", "real")
    for i in range(4):
        write_run(c, f"r000{i}", [row(i, success=True, sct=0.5)])
    write_eval(tmp_path / "unused", {})  # the builder's eval.json, then this folder's with its window
    meta = json.loads((tmp_path / "unused" / "eval.json").read_text())
    window = [[r["scene_id"], r["episode_id"]] for r in (row(i, True) for i in range(3))]
    meta["agents"] = {"a": {"graph": "g.yaml", "modes": ["real"], "episodes": {"real": window}}}
    (tmp_path / "eval.json").write_text(json.dumps(meta))
    got = read_eval(tmp_path)["a"]["real"]
    assert got is not None and [r["episode_id"] for r in got.rows] == ["0-0", "0-1", "0-2"]
    assert got.outside == 1 and len(got.markers) == 3 and sum(got.gap_hist["counts"]) == 27
    write_report([tmp_path], tmp_path / "rep", 0)
    assert "a real: 1 finished episodes in the folder are outside the latest eval's episodes" in \
        (tmp_path / "rep" / "report.md").read_text()
    del meta["agents"]["a"]["episodes"]  # an eval.json from before windows were recorded: every run counts
    (tmp_path / "eval.json").write_text(json.dumps(meta))
    assert len(read_eval(tmp_path)["a"]["real"].rows) == 4


def test_the_report_says_when_a_cells_runs_ran_at_several_commits(tmp_path: Path) -> None:
    write_eval(tmp_path, {"a": {"real": [row(0, True)]}})
    c = cell(tmp_path, "a", "real")
    write_run(c, "r0001", [row(1, True)])
    for name, commit in (("r0000", "abc1234"), ("r0001", "def5678")):
        marker = json.loads((c.folder / f"{name}.json").read_text())
        (c.folder / f"{name}.json").write_text(json.dumps({**marker, "commit": commit}))
    write_report([tmp_path], tmp_path / "rep", 0)
    assert "a real: its runs ran at 2 commits: abc1234 (1 runs), def5678 (1 runs)" in \
        (tmp_path / "rep" / "report.md").read_text()
