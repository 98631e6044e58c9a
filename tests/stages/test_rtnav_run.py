"""The RTNav agent under the real supervisor: one short `real` episode that it must finish at its
target, with the stand-ins that make it repeatable (the `semantic` detector, the `oracle` VLM)."""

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


@pytest.fixture(scope="module")
def episode_file(tmp_path_factory: pytest.TempPathFactory) -> str:
    """The nearest-goal episode of a generated apartment (the agent should need well under a minute)."""
    episodes = sorted(generate(seed=1, scenes=1, per_scene=10), key=lambda e: e.geodesic_distance)
    out = tmp_path_factory.mktemp("episodes")
    return str(write_split(out, "val_mini", episodes[:1], list(TARGETS)))


def test_rtnav_reaches_its_target_in_real_time(tmp_path: Path, episode_file: str) -> None:
    doc = load_doc(ROOT / "profiles" / "rtnav-oracle.yaml")
    doc["stages"]["sim"]["params"]["max_episode_s"] = 200  # t* 11 s; room for a machine 2-5x slower than ours
    # the oracle's verification exact: its 5% of flipped answers (seeded per request, whose ids
    # depend on timing) once confirmed a false TV of the semantic detector 4.3 m from the real one
    doc["stages"]["vlm"]["params"]["backend"]["verify_accuracy"] = 1.0
    p = Pipeline(tmp_path, doc, clock="real", extra=["--episodes", episode_file, "--limit", "1"])
    try:
        assert p.wait_exit(timeout=400) == 0, p.output
    finally:
        p.kill()
    assert processes_mentioning(str(p.run_dir)) == []
    (ep,) = [json.loads(ln) for ln in (p.run_dir / "episodes.jsonl").read_text().splitlines()]
    assert ep["success"] and ep["end_reason"] == "stop: found", ep
    assert ep["detection_fps"] > 2 and ep["vlm_calls"].get("verify", 0) >= 1, ep
    decisions = [json.loads(ln) for ln in (p.run_dir / "decisions.jsonl").read_text().splitlines()]
    kinds = [d["kind"] for d in decisions]
    assert kinds[0] == "episode" and "spin_done" in kinds and "accept" in kinds and kinds[-1] == "stop"
    assert any(d["kind"] == "synonyms" and d["reason"] == "proposed" for d in decisions), decisions[:5]
    summary = json.loads((p.run_dir / "summary.json").read_text())
    # the world kept its 30 Hz beside the whole agent, as well as this machine's renderer allows: a
    # 320x240 lit render with masks takes 42 ms p50 on the slowest 2-vCPU VM measured (Xeon @ 2.0 GHz,
    # docs/results/render), more than a 33 ms tick, so each render step (one in three) can miss a
    # tick: 8.7% were missed over 10 episodes there (docs/results/agent-oracle), 23.1% in this one
    # episode on a clean-clone CI run there (e73d1af), 0.02-0.16% on the faster machines before. The
    # bound catches a world that stalls (nearly every tick missed), not a slow VM.
    assert summary["success_rate"] == 1.0 and summary["sim_missed_ticks_fraction"] < 0.5, summary


# Not in `make test` (`make test-long`): its outcome rides on the wall clock. The 10 Hz planner decides
# between actions that take no wall time, so how many actions fall between two decisions depends on the
# machine's speed; on a quiet machine (CI at e38aa1b, and here twice after) the robot passed the TV side
# on and explored the flat to its end without a detection ("stop: explored"), where four runs under load
# had found it. A deterministic version needs `sync` on the lockstep clock (issue 22's coordinator).
@pytest.mark.long
def test_rtnav_with_discrete_actions_in_sync_mode(tmp_path: Path, episode_file: str) -> None:
    """The synchronous baselines' executor: the same agent, the nav stage sending discrete actions on
    a timer, the world waiting for each; the episode must end at its target within the action budget."""
    doc = load_doc(ROOT / "profiles" / "rtnav-oracle.yaml")
    doc["stages"]["sim"]["params"]["max_actions"] = 500  # ObjectNav's budget
    nav = doc["stages"]["nav"]
    nav.pop("trigger")
    nav["rate_hz"] = 30
    nav.setdefault("params", {})["executor"] = {"name": "discrete", "wait_for_map": True}
    path = doc["stages"]["path"]
    path.pop("trigger")  # the world waits for an action: no new state comes to trigger a plan
    path["rate_hz"] = 30  # a plan per action as soon as the map has its frame
    path.setdefault("params", {}).update(every_bump=True)
    p = Pipeline(tmp_path, doc, clock="sync", extra=["--episodes", episode_file, "--limit", "1"])
    try:
        assert p.wait_exit(timeout=400) == 0, p.output
    finally:
        p.kill()
    (ep,) = [json.loads(ln) for ln in (p.run_dir / "episodes.jsonl").read_text().splitlines()]
    # the 10 Hz planner decides between actions that take no wall time, so where exactly it stops
    # varies from run to run: at the target, not pushing into the furniture on the way. A blocked
    # MoveForward stalls for 1 s (30 collided ticks), and the discrete escape probes headings with
    # steps: 17-38 blocked steps in four runs of this episode (gen-1000 since its doorways are
    # whole); without the escape it pushed 464 times into one obstacle, and before bumps were
    # replanned on, 94 times into furniture
    blocked_steps = ep["collisions"] / 30
    assert ep["end_reason"] == "stop: found" and ep["dtg_m"] < 0.5 and blocked_steps < 60, ep
