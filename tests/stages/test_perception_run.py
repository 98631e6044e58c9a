"""Perception under the real supervisor: a detector and the mapper beside the oracle driver."""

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


# `make test-long`: the shipped agent's test (test_rtnav_shipped.py) runs the same CenterNet and mapper
# under the supervisor, its detections reaching the object graph, in the suite's 15 minutes (this one,
# a whole `sync` episode, took 94 s of them on CI's machine)
@pytest.mark.long
def test_perception_graph_detects_and_maps_while_the_oracle_drives(tmp_path: Path, episode_file: str) -> None:
    """CenterNet, the graph's default; the `semantic` stand-in runs under the supervisor in the
    agent's tests (tests/stages/test_rtnav_run.py, profiles/rtnav-oracle.yaml)."""
    doc = load_doc(Path(__file__).parents[2] / "profiles" / "perception.yaml")
    p = Pipeline(tmp_path, doc, clock="sync", extra=["--episodes", episode_file, "--limit", "1"])
    try:
        assert p.wait_exit(timeout=300) == 0, p.output
    finally:
        p.kill()
    assert processes_mentioning(str(p.run_dir)) == []
    summary = json.loads((p.run_dir / "summary.json").read_text())
    assert summary["episodes"] == 1 and summary["success_rate"] == 1.0, summary
    assert summary["startup_s"] > 0
    profile = json.loads((p.run_dir / "profile.json").read_text())["stages"]
    assert profile["detect"]["steps"] > 0 and profile["mapper"]["steps"] > 0, (summary, p.output)
    assert profile["detect"]["restarts"] == 0 and profile["mapper"]["restarts"] == 0
    (graph,) = [json.loads(ln) for ln in (p.run_dir / "objects.jsonl").read_text().splitlines()]
    assert graph["index"] == 0 and isinstance(graph["objects"], list)
    assert graph["detection_messages"] > 0, graph  # the detector's messages reached the object graph
