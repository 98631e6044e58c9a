"""One eval end to end: RTNav with the stand-ins, one short real-mode episode in lockstep (160x120,
flat shading, a 5 s budget: cheap), into table.json and report.md."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

EPISODES = "data/objectnav/val_mini/val_mini.json.gz"


@pytest.mark.skipif(not Path(EPISODES).exists(), reason="no val_mini episodes (make data)")
def test_eval_one_episode(tmp_path: Path) -> None:
    out = tmp_path / "ev"
    cmd = [sys.executable, "-m", "pipeline", "eval", "--agent", "rtnav:real=profiles/rtnav-oracle.yaml",
           "--episodes", EPISODES, "--modes", "sync,real", "--clock", "lockstep", "--limit", "1", "--seed", "1",
           "--set", "stages.sim.params.max_episode_s=5", "--set", "stages.sim.params.width=160",
           "--set", "stages.sim.params.height=120", "--set", "stages.sim.params.shading=flat", "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=400)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "rtnav real: 1 episodes" in done.stdout and "rtnav sync" not in done.stdout
    t = json.loads((out / "table.json").read_text())
    real = t["agents"]["rtnav"]["real"]
    assert t["agents"]["rtnav"]["sync"] is None and real["episodes"] == 1
    assert real["completion_s"]["value"] == pytest.approx(5.0, abs=1.5)  # the 5 s budget, then timeout
    marker = json.loads((out / "rtnav" / "real" / "r0000.json").read_text())
    assert marker["state"] == "done" and marker["seed"] == 1 and marker["clock"] == "lockstep"
    assert (out / "rtnav" / "real" / "r0000" / "summary.json").exists()
    assert "| rtnav | -/1 | - |" in (out / "report.md").read_text()
    picture = out / "rtnav" / "real" / "episodes" / "0-0.png"  # drawn by the run, gathered by the eval
    assert picture.read_bytes() == (out / "rtnav" / "real" / "r0000" / "episodes" / "0-0.png").read_bytes()
    assert (out / "rtnav" / "real" / "r0000" / "maps" / "0.npz").exists()  # the mapper's dump it is drawn from
