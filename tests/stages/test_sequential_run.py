"""The synchronous light baseline under the real supervisor: one val_mini episode in `sync`, cut to
24 actions (the start spin and a frontier), with the `semantic` stand-in detector on flat renders.
Each loop detects the one frame the last action produced, plans on it, and sends exactly one action.
Slow: six stage processes start (about 40 s on the 2-core VM), then about 0.3 s a loop."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.graph import load_doc
from tests.pipeline.harness import Pipeline, processes_mentioning

ROOT = Path(__file__).parents[2]
VAL_MINI = ROOT / "data" / "objectnav" / "val_mini" / "val_mini.json.gz"
ACTIONS = 24
pytestmark = [pytest.mark.slow, pytest.mark.long]  # 93 s on the 2-core VM, 55 of them the processes' start


@pytest.mark.skipif(not VAL_MINI.exists(), reason="no val_mini episodes (make data)")
def test_sequential_light_runs_one_action_per_loop_in_sync(tmp_path: Path) -> None:
    doc = load_doc(ROOT / "profiles" / "sequential-light.yaml")
    p = Pipeline(tmp_path, doc, clock="sync", extra=[
        "--episodes", str(VAL_MINI), "--limit", "1", "--quiet",
        "--set", "stages.detector.params.backend=semantic", "--set", "stages.sim.params.shading=flat",
        "--set", f"stages.sim.params.max_actions={ACTIONS}"])
    try:
        assert p.wait_exit(timeout=300) == 0, p.output
    finally:
        p.kill()
    assert processes_mentioning(str(p.run_dir)) == []
    (ep,) = [json.loads(ln) for ln in (p.run_dir / "episodes.jsonl").read_text().splitlines()]
    assert ep["end_reason"] in ("timeout", "stop: found", "stop: explored"), ep
    loops = ACTIONS if ep["end_reason"] == "timeout" else ep["detector_frames"]
    # one detection, one decision per action: the loop is strict, every stage on the same frame
    assert ep["detector_frames"] == ep["planner_frames"] == loops, ep
    assert ep["planner_frame_mismatches"] == ep["path_frame_mismatches"] == ep["detector_loops_lost"] == 0, ep
    kinds = [json.loads(ln)["kind"] for ln in (p.run_dir / "decisions.jsonl").read_text().splitlines()]
    assert "spin_done" in kinds and "frontier" in kinds, kinds  # it planned
    (graph,) = [json.loads(ln) for ln in (p.run_dir / "objects.jsonl").read_text().splitlines()]
    assert graph["detection_messages"] == loops and graph["objects"], graph  # it detected
