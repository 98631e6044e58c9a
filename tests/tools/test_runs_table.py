"""tools.runs_table: finished runs side by side, from their files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tools.runs_table import main


def make_run(root: Path, name: str, fixed_ms: float, episodes: list[dict]) -> Path:
    run = root / name
    run.mkdir()
    (run / "summary.json").write_text(json.dumps({"success_rate": 0.5, "spl": 0.25, "sct": 0.125}))
    (run / "episodes.jsonl").write_text("".join(json.dumps(e) + "\n" for e in episodes))
    (run / "lockstep.json").write_text(json.dumps({"latency": {"vlm": {"fixed_ms": fixed_ms}}}))
    return run


def test_rows_count_answers_used_expired_and_end_reasons(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    eps = [{"vlm_calls": {"verify": 3, "choose": 2}, "vlm_errors": {"expired": 2}, "vlm_expired": 2,
            "end_reason": "stop: found"},
           {"vlm_calls": {"verify": 1}, "vlm_errors": {}, "vlm_expired": 0, "end_reason": "timeout"}]
    run = make_run(tmp_path, "a", 3000, eps)
    assert main([str(run), "--label", "vlm"]) == 0
    line = capsys.readouterr().out.splitlines()[2]
    assert line.split() == ['{"fixed_ms":', '3000}', "2", "0.500", "0.250", "0.125", "4", "2", "stop:", "found",
                            "x1,", "timeout", "x1"]


def test_a_folder_that_is_not_a_run_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main([str(tmp_path)]) == 2
    assert capsys.readouterr().err.startswith(f"error: {tmp_path}: not a finished run folder")
