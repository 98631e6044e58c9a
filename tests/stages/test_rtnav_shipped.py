"""The shipped agent itself (`profiles/rtnav.yaml`: CenterNet, the mapper, the planner, Gemma 3 270M),
one short `real` episode under the supervisor: it must detect, ask the VLM, fold its answers and end
with a reason. Whether it succeeds is not asserted (25 s of sim time: the spin takes 12 s, a `choose` answer
comes about 2.5 s after each question, against a 4 s deadline); the stand-ins' test
(test_rtnav_run.py) asserts that. On the wall clock: under a load of 13 on 2 cores here, the sim
missed 70% of its ticks and Gemma's only answer expired; on a quiet machine it answers in time."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.graph import load_doc
from stages.sim.episodes import write_split
from tests.pipeline.harness import Pipeline, processes_mentioning
from tools.generate_episodes import TARGETS, generate

pytestmark = pytest.mark.slow
ROOT = Path(__file__).parents[2]
END_REASONS = {"stop: found", "stop: explored", "timeout"}
ANSWERED = {"choice_stale"}  # an answer with a choice (errors are not); verdicts count only with a p_yes


def rows(path: Path) -> list[dict]:
    return [json.loads(ln) for ln in path.read_text().splitlines()]


def test_the_shipped_agent_detects_asks_folds_answers_and_ends_with_a_reason(tmp_path: Path) -> None:
    episodes = sorted(generate(seed=1, scenes=1, per_scene=10), key=lambda e: e.geodesic_distance)
    episode_file = str(write_split(tmp_path / "episodes", "val_mini", episodes[:1], list(TARGETS)))
    doc = load_doc(ROOT / "profiles" / "rtnav.yaml")
    doc["stages"]["sim"]["params"]["max_episode_s"] = 25
    p = Pipeline(tmp_path, doc, clock="real", extra=["--episodes", episode_file, "--limit", "1"])
    try:
        assert p.wait_exit(timeout=300) == 0, p.output
    finally:
        p.kill()
    assert processes_mentioning(str(p.run_dir)) == []
    (ep,) = rows(p.run_dir / "episodes.jsonl")
    assert ep["end_reason"] in END_REASONS, ep
    assert ep["detector_frames"] > 10, ep  # CenterNet saw frames of its own
    # no planner row: the planner never finished an episode (restarted, e.g. taken as hung under load)
    assert "planner_requests" in ep, (ep, p.output[-3000:])
    assert sum(ep["planner_requests"].values()) >= 1, ep  # it asked
    decisions = rows(p.run_dir / "decisions.jsonl")
    folded = [d for d in decisions
              if d["kind"] in ANSWERED or (d["kind"] == "frontier" and d["reason"] == "VLM choice")
              or (d["kind"] in ("accept", "reject") and "p_yes" in d)]
    assert folded, [d["kind"] for d in decisions]  # an answer of Gemma's reached the planner
    summary = json.loads((p.run_dir / "summary.json").read_text())
    assert summary["vlm_backend"] == "local" and summary["vlm_answered"] >= 1, summary
    profile = json.loads((p.run_dir / "profile.json").read_text())
    stages = profile["stages"]
    vlm = stages["vlm"]
    assert vlm["steps"] > 0 and "budget_misses" in vlm, vlm
    assert all(stages[s]["restarts"] == 0 for s in ("detector", "mapper", "planner", "vlm")), stages
    (graph,) = rows(p.run_dir / "objects.jsonl")
    assert graph["index"] == 0 and graph["detection_messages"] > 0, graph  # detections reached the object graph
