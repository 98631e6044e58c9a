"""The results hook: what stages write into the run folder, merged into summary.json and printed."""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.results import format_results, merge_records, merge_results
from pipeline.stage import Column, Stage, StageContext
from tests.pipeline.graphs import toy_chain
from tests.pipeline.harness import Pipeline


def test_results_files_merge_into_one_summary(tmp_path: Path) -> None:
    for name, fields, cols in (("a", {"x": 0.5, "n": 3}, [Column("x", "X", ".2f")]),
                               ("b", {"y": 2.0}, [Column("y", "Y", ".1f"), Column("missing", "M", "d")])):
        ctx = StageContext.for_test(Stage, name=name, run_dir=tmp_path)
        ctx.write_results(fields, cols, [f"{name} says hello"])
    (tmp_path / "results" / "broken.json").write_text("{")
    summary = merge_results(tmp_path)
    assert summary["x"] == 0.5 and summary["y"] == 2.0 and summary["n"] == 3
    assert [c["key"] for c in summary["columns"]] == ["x", "y", "missing"]
    assert summary["warnings"] == ["a says hello", "b says hello", "broken.json: unreadable results file, left out"]
    table = format_results(summary)
    assert table.splitlines()[0].split() == ["X", "Y"] and table.splitlines()[2].split() == ["0.50", "2.0"]
    assert format_results({"columns": []}) is None


def test_profile_json_read_back_has_missed_ticks_pct(tmp_path: Path) -> None:
    p = Pipeline(tmp_path, toy_chain(work_ms=5), duration=2)
    try:
        assert p.wait_exit(timeout=60) == 0, p.output
    finally:
        p.kill()
    stages = json.loads((p.run_dir / "profile.json").read_text())["stages"]
    camera, relay = stages["camera"], stages["relay"]
    total = camera["steps"] + camera["missed_ticks"]
    # a machine too loaded to tick the camera once in 2 s has no share to give: None, as for a triggered stage
    assert camera["missed_ticks_pct"] == (round(100 * camera["missed_ticks"] / total, 3) if total else None)
    assert relay["missed_ticks_pct"] is None  # a triggered stage has no ticks to miss
    summary = json.loads((p.run_dir / "summary.json").read_text())
    assert summary["columns"] == [] and "episodes" not in summary  # a graph without a scoring stage


def test_records_of_every_stage_are_joined_by_key(tmp_path: Path) -> None:
    sim = StageContext.for_test(Stage, name="sim", run_dir=tmp_path)
    det = StageContext.for_test(Stage, name="detector", run_dir=tmp_path)
    sim.write_record("episodes", 1, {"success": True})
    det.write_record("episodes", 0, {"detection_fps": 4.0})
    sim.write_record("episodes", 0, {"success": False})
    det.write_record("episodes", 1, {"detection_fps": 2.0})
    det.write_record("episodes", 1, {"detection_fps": 3.0})  # restarted: reports again, the last one counts
    with open(tmp_path / "records" / "episodes" / "detector.jsonl", "a") as f:
        f.write('{"key": 2, "detec')  # a line cut short by a kill
    assert merge_records(tmp_path) == ["episodes"]
    rows = [json.loads(ln) for ln in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert rows == [{"success": False, "detection_fps": 4.0}, {"success": True, "detection_fps": 3.0}]
