"""tools.fidelity: a replay's rates, blind gaps, SR and SCT against the real runs, from their files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tools.fidelity import compare, main


def make_run(root: Path, name: str, det_hz: float, gap: tuple[float, float], sr: float, sct: float) -> Path:
    run = root / name
    run.mkdir()
    stages = {"sim": {"achieved_hz": 30.0}, "detector": {"achieved_hz": det_hz,
                                                         "blind_gap_ms": {"p50": gap[0], "p95": gap[1]}}}
    (run / "profile.json").write_text(json.dumps({"stages": stages}))
    (run / "summary.json").write_text(json.dumps({"success_rate": sr, "sct": sct}))
    return run


def test_each_figure_against_its_target(tmp_path: Path) -> None:
    replay = make_run(tmp_path, "replay", 9.6, (100, 140), 0.67, 0.30)
    reals = [make_run(tmp_path, "r1", 10.0, (100, 120), 0.67, 0.25), make_run(tmp_path, "r2", 9.0, (90, 200), 1.0, 0.4)]
    rows = {r["figure"]: r for r in compare(replay, reals)}
    assert rows["detector rate (Hz)"]["diff"] == pytest.approx(-0.04) and rows["detector rate (Hz)"]["within"]
    assert rows["detector blind gap p50 (ms)"]["within"] and not rows["detector blind gap p95 (ms)"]["within"]
    assert rows["success_rate"]["within"] and rows["success_rate"]["real"] == "0.67..1"
    assert rows["sct"]["within"]


def test_a_folder_that_is_no_run_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main([str(tmp_path), str(tmp_path)]) == 2
    assert capsys.readouterr().err.startswith(f"error: {tmp_path}: not a finished run folder")
