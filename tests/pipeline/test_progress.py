"""The progress line of `python -m pipeline run`: its text, and that it shows only on a terminal."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest

from pipeline.cli import main
from pipeline.progress import Progress, format_line, read_progress
from pipeline.stage import StageContext
from stages.toy import Countdown
from tests.pipeline.graphs import write_graph

LINES = [
    (Progress(0, 30, "episodes"), 5.0, 0, "episodes 0/30 [00:05 elapsed, ? left]"),
    (Progress(3, 30, "episodes", {"SR": "0.667"}), 60.0, 0, "episodes 3/30, SR 0.667 [01:00 elapsed, 09:00 left]"),
    (Progress(29, 30, "episodes", {"SR": "0.500", "SPL": "0.41"}), 3625.0, 0,
     "episodes 29/30, SR 0.500, SPL 0.41 [1:00:25 elapsed, 02:05 left]"),
    (Progress(30, 30, "episodes", {"SR": "1.000"}), 90.0, 0, "episodes 30/30, SR 1.000 [01:30 elapsed, 00:00 left]"),
    (Progress(12, 30, "episodes"), 60.0, 10, "episodes 12/30 [01:00 elapsed, 09:00 left]"),  # the pace since it showed
    (Progress(4, None, "ticks", {"x": "1"}), 2.0, 0, "ticks 4, x 1 [00:02 elapsed]"),  # no total: no estimate
]


@pytest.mark.parametrize(("progress", "elapsed", "initial", "line"), LINES)
def test_the_line(progress: Progress, elapsed: float, initial: int, line: str) -> None:
    assert format_line(progress, elapsed, initial) == line


def test_a_stage_writes_what_the_line_reads(tmp_path: Path) -> None:
    assert read_progress(tmp_path) is None
    ctx = StageContext.for_test(Countdown, {"steps": 4}, run_dir=tmp_path, name="count")
    ctx.write_progress(1, 4, "beats", {"left": "3"})
    assert read_progress(tmp_path) == Progress(1, 4, "beats", {"left": "3"})


def countdown(steps: int) -> dict[str, Any]:
    return {"stages": {"count": {"impl": "stages.toy:Countdown", "rate_hz": 20, "budget_ms": 20,
                                 "params": {"steps": steps}}}}


def run(tmp_path: Path, capsys: pytest.CaptureFixture[str], *flags: str) -> str:
    tmp_path.mkdir(exist_ok=True)
    path = write_graph(tmp_path, countdown(30))
    assert main(["run", path, "--out", str(tmp_path / "run"), *flags]) == 0
    return capsys.readouterr().out


def test_no_progress_line_when_stdout_is_not_a_terminal(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = run(tmp_path, capsys)
    assert "\r" not in out and "beats" not in out, out
    assert out.startswith(f"run folder: {tmp_path / 'run'}\nstopped: "), out  # as before: no line in between


def test_the_line_on_a_terminal_and_off_with_quiet(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys.stdout, "isatty", lambda: True)
    out = run(tmp_path / "a", capsys)
    assert "\rbeats " in out and "/30, left " in out, out
    assert out.count("\n") == run(tmp_path / "b", capsys, "--quiet").count("\n")  # one line that updates
    assert "beats" not in run(tmp_path / "c", capsys, "--quiet")
