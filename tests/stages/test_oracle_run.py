"""The oracle under the real supervisor, in both modes: the benchmark's sanity check end to end."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.graph import load_doc
from stages.sim.episodes import write_split
from tests.pipeline.harness import Pipeline, processes_mentioning
from tools.generate_episodes import TARGETS, generate

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def episode_file(tmp_path_factory: pytest.TempPathFactory) -> str:
    out = tmp_path_factory.mktemp("episodes")
    return str(write_split(out, "val_mini", generate(seed=9, scenes=1, per_scene=2), list(TARGETS)))


@pytest.mark.parametrize("clock", ["real", pytest.param("sync", marks=pytest.mark.long)])  # sync: test_rtnav_run
def test_oracle_episode_under_the_supervisor(tmp_path: Path, episode_file: str, clock: str) -> None:
    doc = load_doc(Path(__file__).parents[2] / "profiles" / "oracle.yaml")
    p = Pipeline(tmp_path, doc, clock=clock, extra=["--episodes", episode_file, "--limit", "1"])
    try:
        assert p.wait_exit(timeout=240) == 0, p.output
    finally:
        p.kill()
    assert processes_mentioning(str(p.run_dir)) == []
    summary = json.loads((p.run_dir / "summary.json").read_text())
    assert summary["stop_reason"].startswith("stage sim finished")
    assert summary["episodes"] == 1 and summary["success_rate"] == 1.0, summary
    assert summary["spl"] >= 0.95 and summary["sct_turn_aware"] >= 0.9, summary
    if clock == "real":
        assert summary["sim_missed_ticks_fraction"] < 0.01, summary  # the world kept over 99% of its ticks
    lines = (p.run_dir / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["success"] is True
    assert "SCT turn-aware" in p.output


def test_bad_episode_input_is_one_line_and_nonzero(tmp_path: Path) -> None:
    import subprocess
    import sys

    from stages.sim.episodes import Episode, Goal, ViewPoint, yaw_quaternion

    goal = Goal([1.0, 0.0, 1.0], 1, "x", "tv", view_points=[ViewPoint([1.0, 0.0, 1.2], yaw_quaternion(0))])
    bad_scene = write_split(tmp_path / "a", "val", [Episode("0", "hm3d/val/nope.basis.glb", [1.0, 0.0, 1.0],
                                                            yaw_quaternion(0), "tv", 2.0, 2.0, [goal])], ["tv"])
    truncated = tmp_path / "b.json.gz"
    truncated.write_bytes(bad_scene.read_bytes()[:20])
    for path, needle in ((bad_scene, "unknown scene 'hm3d/val/nope.basis.glb'"), (truncated, "corrupt or truncated")):
        run_dir = tmp_path / f"run-{path.stem}"
        out = subprocess.run([sys.executable, "-m", "pipeline", "run", "profiles/oracle.yaml", "--episodes", str(path),
                              "--out", str(run_dir)], capture_output=True, text=True, timeout=120,
                             cwd=Path(__file__).parents[2])
        assert out.returncode == 2, out.stdout + out.stderr
        assert out.stderr.count("\n") == 1 and needle in out.stderr and "Traceback" not in out.stderr, out.stderr
        assert processes_mentioning(str(run_dir)) == []
