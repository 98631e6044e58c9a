"""`eval --ray` against a Ray cluster on 127.0.0.1 that the test starts and stops: a head (no CPU
of its own) and two worker nodes (one CPU each), inside network and PID namespaces of their own
(`unshare --net --pid --fork --mount-proc`, the loopback interface alone up: Ray cannot reach any
other host, and ending the namespace ends every process Ray started). Two tiny lockstep episodes,
one per worker, give the same folder layout, per-episode records and table as a local eval of the
same episodes. Without Ray: a task's body and the gathering of what it returns, on a stand-in run."""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from pathlib import Path

import pytest

from bench.ray_eval import EPISODES, eval_command, run_cluster
from pipeline.errors import UserError
from pipeline.evaluation.execute import Pending, _finish
from pipeline.evaluation.ray_runner import _gather, check_address
from pipeline.evaluation.ray_task import run_remote
from tests.pipeline.evaluation.builders import cell, refs

EVAL = eval_command(limit=2, max_episode_s=3)


# Stands in for `pipeline run` in a task: writes a run folder where --out says, prints its path.
FAKE_RUN = """
import sys
from pathlib import Path
run = Path(sys.argv[sys.argv.index("--out") + 1])
(run / "episodes").mkdir(parents=True)
(run / "episodes.jsonl").write_text('{"episode_id": "0-2", "success": true}\\n')
(run / "episodes" / "0-2.png").write_bytes(b"png")
print(f"run folder: {run}")
sys.exit(int(sys.argv[1]))
"""


def test_task_body_and_gathering(tmp_path: Path) -> None:
    c = cell(tmp_path, episodes=refs(3))
    p = Pending(c, c.episodes[2:], "r0002")
    cmd = [sys.executable, "-c", FAKE_RUN, "0", "--out", str(p.run_dir)]
    result = run_remote(cmd, p.name, str(tmp_path))
    assert result["rc"] == 0 and not p.run_dir.exists()  # run in a scratch folder, sent back whole
    _gather(p, result)
    assert _files(p.run_dir) == ["episodes.jsonl", "episodes/0-2.png"]
    assert (c.folder / "r0002.log").read_text() == f"run folder: {p.run_dir}\n"  # the path as the local runner's
    assert _finish(p, result["rc"], ray_node=result["node"]) == "done"
    marker = json.loads((c.folder / "r0002.json").read_text())
    assert marker["state"] == "done" and marker["ray_node"] and marker["command"] == p.command()
    _gather(p, run_remote([sys.executable, "-c", FAKE_RUN, "3", "--out", "x"], p.name, str(tmp_path)))  # a retry
    assert _files(p.run_dir) == ["episodes.jsonl", "episodes/0-2.png"] and _finish(p, 3) == "failed"


def test_address_checked_in_one_line() -> None:
    for address, msg in (("127.0.0.1:1", "no Ray head answers there"), ("nohost", "expected HOST:PORT")):
        with pytest.raises(UserError, match=msg):
            check_address(address)


def _can_namespace() -> bool:
    return os.geteuid() == 0 and shutil.which("unshare") is not None and shutil.which("ip") is not None


def _files(run: Path) -> list[str]:
    return sorted(str(p.relative_to(run)) for p in run.rglob("*") if p.is_file())


def _jsonl(path: Path) -> list[dict]:
    return [json.loads(s) for s in path.read_text().splitlines()]


@pytest.mark.slow
@pytest.mark.long  # 103 s on the 2-core VM: Ray's head and workers take 30 s to start
@pytest.mark.skipif(not Path(EPISODES).exists(), reason="no val_mini episodes (make data)")
@pytest.mark.skipif(not _can_namespace(), reason="needs root, unshare and ip (a network namespace)")
@pytest.mark.parametrize("kill", [False, True], ids=["", "a-worker-killed"])
def test_ray_eval_equals_local(tmp_path: Path, kill: bool) -> None:
    """With a worker node killed while it runs an episode: no episode lost, none repeated, the same
    records and table as the local eval (the lost task run again on the other node)."""
    pytest.importorskip("ray")
    ray_out, local_out = tmp_path / "ray", tmp_path / "local"
    t0 = time.monotonic()
    done = run_cluster(ray_out, local_out, EVAL, local_chunk=2, kill=kill, timeout_s=500)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    print(done.stdout.splitlines()[-1], f"; {time.monotonic() - t0:.1f} s in all")
    cell_r, cell_l = ray_out / "rtnav" / "real", local_out / "rtnav" / "real"
    assert sorted(p.name for p in cell_r.iterdir()) == ["episodes", "r0000", "r0000.json", "r0000.log", "r0001",
                                                        "r0001.json", "r0001.log"]
    for name in ("episodes.jsonl", "decisions.jsonl", "objects.jsonl"):  # per episode, as the local run's
        by_ray = [r for run in ("r0000", "r0001") for r in _jsonl(cell_r / run / name)]
        assert by_ray == _jsonl(cell_l / "r0000" / name), name
    # the same run folder layout, file for file (the local run holds both episodes' files)
    assert set(_files(cell_r / "r0000")) | set(_files(cell_r / "r0001")) == set(_files(cell_l / "r0000"))
    nodes = set()
    for run in ("r0000", "r0001"):
        m = json.loads((cell_r / f"{run}.json").read_text())
        assert m["state"] == "done" and m["missing"] == [] and m["rc"] == 0
        assert m["command"][m["command"].index("--out") + 1] == str(cell_r / run)  # as the local runner's
        nodes.add(m["ray_node"])
        assert f"run folder: {cell_r / run}" in (cell_r / f"{run}.log").read_text()
    if kill:  # the killed node's episode ran again on the survivor: both there, each once
        assert "killed raylet" in done.stdout and len(nodes) == 1, done.stdout
    else:
        assert len(nodes) == 2  # one episode on each worker
    tr, tl = (json.loads((o / "table.json").read_text()) for o in (ray_out, local_out))
    assert tr["agents"] == tl["agents"] and tr["agents"]["rtnav"]["real"]["episodes"] == 2
    assert sorted(p.name for p in (cell_r / "episodes").iterdir()) == ["0-0.png", "0-1.png"]
