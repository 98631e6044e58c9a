"""The agent in lockstep (profiles/rtnav-oracle.yaml, the stand-ins): a run is a function of its seed,
whether its stages run in one process or one process each under the coordinator, and an episode run
alone is the same episode as inside the list.

Short episodes (a 3 s budget) at 160x120 with flat shading keep this cheap; what is compared is
everything the run writes per episode and the digest of everything each stage published. The two
episodes are generated here (one apartment), so the test needs no `make data`.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.cli import load_checked
from pipeline.lockstep_run import LockstepRun
from stages.sim.episodes import write_split
from tools.generate_episodes import TARGETS, generate

SETS = ["stages.sim.params.max_episode_s=3", "stages.sim.params.width=160", "stages.sim.params.height=120",
        "stages.sim.params.shading=flat"]


@pytest.fixture(scope="module")
def episode_file(tmp_path_factory: pytest.TempPathFactory) -> str:
    out = tmp_path_factory.mktemp("episodes")
    return str(write_split(out, "val_mini", generate(seed=9, scenes=1, per_scene=2), list(TARGETS)))


def run(tmp_path: Path, name: str, episodes: str, *sets: str, in_process: bool = True) -> Path:
    graph = load_checked("profiles/rtnav-oracle.yaml", "lockstep",
                         [*SETS, f"stages.sim.params.episodes={episodes}", *sets])
    out = tmp_path / name
    out.mkdir()
    LockstepRun(graph, "profiles/rtnav-oracle.yaml", out, in_process=in_process).run()
    return out


def rows(run_dir: Path, name: str) -> list[dict]:
    return [json.loads(line) for line in (run_dir / name).read_text().splitlines()]


def test_lockstep_runs_repeat_byte_for_byte_and_an_episode_alone_is_the_same_episode(tmp_path: Path,
                                                                                      episode_file: str) -> None:
    a = run(tmp_path, "a", episode_file, "stages.sim.params.limit=2")
    b = run(tmp_path, "b", episode_file, "stages.sim.params.limit=2", in_process=False)  # a process per stage
    for name in ("episodes.jsonl", "decisions.jsonl", "objects.jsonl"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    digests = json.loads((a / "lockstep.json").read_text())["digests"]
    assert digests == json.loads((b / "lockstep.json").read_text())["digests"]
    assert all(digests[s]["messages"] > 0 for s in ("sim", "detector", "mapper", "planner", "vlm")), digests
    episodes = rows(a, "episodes.jsonl")
    assert len(episodes) == 2 and all(e.get("detector_frames", 1) > 0 for e in episodes)

    alone = run(tmp_path, "alone", episode_file, "stages.sim.params.first=1", "stages.sim.params.limit=1")
    assert rows(alone, "episodes.jsonl") == episodes[1:]
    decided = [r for r in rows(a, "decisions.jsonl") if r["index"] == 1]
    assert decided and rows(alone, "decisions.jsonl") == decided
    objects = [r for r in rows(a, "objects.jsonl") if r["index"] == 1]
    assert rows(alone, "objects.jsonl") == objects
