"""tools.keep_results keeps what a command printed, a run folder's small files and where they came from."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tools.keep_results import keep, keep_eval, run_dir_of


def test_a_run_folders_files_are_kept_with_their_provenance(tmp_path: Path) -> None:
    script = ("import json, pathlib; d = pathlib.Path('runs/r'); d.mkdir(parents=True); "
              "(d / 'summary.json').write_text(json.dumps({'sr': 0.5})); (d / 'trace.json').write_text('{}'); "
              "print('SR 0.5')")
    out = keep("demo", ["python", "-c", script, "--out", "runs/r"], root=tmp_path)
    assert (out / "output.txt").read_text().strip() == "SR 0.5"
    assert json.loads((out / "summary.json").read_text()) == {"sr": 0.5}
    assert not (out / "trace.json").exists()  # large artefacts stay in the run folder
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["command"].startswith("python -c") and prov["exit_code"] == 0
    assert prov["files"] == ["output.txt", "summary.json"] and "vCPU" in prov["machine"]


def test_a_command_that_writes_into_the_kept_folder_itself_is_kept(tmp_path: Path) -> None:
    script = ("import json, pathlib; d = pathlib.Path('docs/results/demo'); "
              "(d / 'summary.json').write_text(json.dumps({'sr': 0.5}))")
    out = keep("demo", ["python", "-c", script, "--out", "docs/results/demo"], root=tmp_path)
    assert json.loads((out / "summary.json").read_text()) == {"sr": 0.5}
    assert json.loads((out / "provenance.json").read_text())["files"] == ["output.txt", "summary.json"]


def test_the_run_folder_of_a_shell_string_is_found() -> None:
    inner = "ip link set lo up && exec python -m pipeline run g.yaml --duration 700 --out runs/dds"
    assert run_dir_of(["unshare", "--net", "sh", "-c", inner]) == Path("runs/dds")
    assert run_dir_of(["python", "-m", "pipeline", "run", "g.yaml", "--out", "runs/x"]) == Path("runs/x")
    assert run_dir_of(["python", "-m", "pipeline", "run", "g.yaml"]) is None


def test_ctrl_c_lets_the_command_stop_in_its_own_way(tmp_path: Path) -> None:
    """subprocess.run kills its child 0.25 s after a Ctrl-C: a run's supervisor would leave its
    shared memory behind. keep waits for the command and keeps what it left."""
    child = ("import signal, sys, time, pathlib\n"
             "signal.signal(signal.SIGINT, lambda *a: (time.sleep(1.0), pathlib.Path('clean').write_text('y'),"
             " print('stopped'), sys.exit(3)))\n"
             "pathlib.Path('ready').write_text('y')\n"
             "time.sleep(60)\n")
    keeper = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler)\n"
              "from pathlib import Path; from tools.keep_results import keep\n"
              f"keep('demo', [sys.executable, '-c', {child!r}], root=Path({str(tmp_path)!r}))\n")
    proc = subprocess.Popen([sys.executable, "-c", keeper], cwd=Path(__file__).resolve().parents[2])
    deadline = time.monotonic() + 30
    while not (tmp_path / "ready").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)  # to keep alone: it passes the signal on
    assert proc.wait(timeout=30) == 0
    assert (tmp_path / "clean").read_text() == "y"  # the command finished its own shutdown
    prov = json.loads((tmp_path / "docs/results/demo/provenance.json").read_text())
    assert prov["interrupted"] is True and prov["exit_code"] == 3
    assert "stopped" in (tmp_path / "docs/results/demo/output.txt").read_text()


def test_an_eval_folders_small_files_are_kept_in_its_layout(tmp_path: Path) -> None:
    src = tmp_path / "runs" / "eval"
    run = src / "rtnav" / "real" / "r0000"
    (run / "records").mkdir(parents=True)
    (src / "rtnav" / "real" / "episodes").mkdir()
    for f, text in [("eval.json", "{}"), ("table.json", "{}"), ("report.md", "# t"), ("sr_budget.png", "png"),
                    ("sr_budget.json", "[]"), ("rtnav/real/r0000.json", "{}"), ("rtnav/real/r0000.log", "log"),
                    ("rtnav/real/episodes/0-1.png", "png"), ("rtnav/real/r0000/summary.json", "{}"),
                    ("rtnav/real/r0000/episodes.jsonl", ""), ("rtnav/real/r0000/trace.json", "{}"),
                    ("rtnav/real/r0000/records/sim.jsonl", "")]:
        (src / f).write_text(text)
    (run / "decisions.jsonl").write_bytes(b"x" * (3 << 20))  # over 2 MB: stays behind
    out = keep_eval("ev", Path("runs/eval"), root=tmp_path)
    kept = sorted(str(f.relative_to(out)) for f in out.rglob("*") if f.is_file())
    assert kept == ["eval.json", "report.md", "rtnav/real/episodes/0-1.png", "rtnav/real/r0000.json",
                    "rtnav/real/r0000/episodes.jsonl", "rtnav/real/r0000/summary.json", "sr_budget.json",
                    "sr_budget.png", "table.json"]


def test_a_folder_without_eval_json_is_refused_in_one_line(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match=r"runs/x: no eval.json"):
        keep_eval("ev", Path("runs/x"), root=tmp_path)
