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
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from pipeline.errors import UserError
from pipeline.evaluation.execute import Pending, _finish
from pipeline.evaluation.ray_runner import _gather, check_address
from pipeline.evaluation.ray_task import run_remote
from tests.pipeline.evaluation.builders import cell, refs

EPISODES = "data/objectnav/val_mini/val_mini.json.gz"
TINY = ["--set", "stages.sim.params.max_episode_s=3", "--set", "stages.sim.params.width=160", "--set",
        "stages.sim.params.height=120", "--set", "stages.sim.params.shading=flat"]
EVAL = [sys.executable, "-m", "pipeline", "eval", "--agent", "rtnav:real=profiles/rtnav-oracle.yaml", "--episodes",
        EPISODES, "--modes", "real", "--clock", "lockstep", "--limit", "2", "--seed", "1", *TINY]

# Runs inside the namespaces: loopback up, a token for Ray's authentication, the head and both
# workers, the eval through them; meanwhile the local eval of the same episodes in one run (--chunk 2:
# one setup; an episode alone is the same as inside a list). Not `ray stop`: the namespace's end
# ends every process Ray started (a PID namespace dies with its first process).
CLUSTER = """
import os, secrets, subprocess, sys, time
from pathlib import Path
exec(KILL_SOURCE)
tmp, out, ref, eval_cmd = Path(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4:]
subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
(tmp / "token").write_text(secrets.token_hex(32))
os.environ.update(RAY_USAGE_STATS_ENABLED="0", RAY_AUTH_TOKEN_PATH=str(tmp / "token"))
local = subprocess.Popen([*eval_cmd, "--out", ref, "--chunk", "2"], stdout=subprocess.DEVNULL)
ray = str(Path(sys.executable).parent / "ray")
node = ["--node-ip-address=127.0.0.1", "--disable-usage-stats", "--object-store-memory=80000000"]
t0 = time.monotonic()
subprocess.run([ray, "start", "--head", "--port=6391", "--num-cpus=0", "--include-dashboard=false",
                f"--temp-dir={tmp / 'r'}", *node], check=True, stdout=subprocess.DEVNULL)
for _ in range(2):  # one after the other: two starting at once race for the node's ports
    subprocess.run([ray, "start", "--address=127.0.0.1:6391", "--num-cpus=1", *node], check=True,
                   stdout=subprocess.DEVNULL)
t1 = time.monotonic()
done = subprocess.Popen([*eval_cmd, "--out", out, "--ray", "127.0.0.1:6391"])
killed = kill_a_worker_node() if os.environ.get("RTNAV_KILL_WORKER") else None
t2 = (done.wait(), time.monotonic())[1]
print(f"killed raylet {killed}" if killed else "", flush=True)
print(f"ray start {t1 - t0:.1f} s, eval through Ray {t2 - t1:.1f} s, local eval {local.wait()} exit", flush=True)
sys.exit(done.returncode or local.returncode)
"""

# With RTNAV_KILL_WORKER: once a task's `pipeline run` runs (its --out in a task's scratch folder), the
# node under it is killed (its raylet, the task's worker process, the run): the node is lost mid-run,
# and Ray must run that task again on the other.
KILL = """
import signal


def _cmdline(pid):
    try:
        return open(f"/proc/{pid}/cmdline", "rb").read().split(b"\\0")
    except OSError:
        return [b""]


def _ppid(pid):
    try:
        return int(open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return 0


def kill_a_worker_node(timeout=180.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for pid in (int(d) for d in os.listdir("/proc") if d.isdigit()):
            cmd = _cmdline(pid)
            out = cmd[cmd.index(b"--out") + 1] if b"--out" in cmd[:-1] else b""
            if b"pipeline" in cmd and b"run" in cmd and b"/rtnav-ray-" in out:
                chain, up = [], _ppid(pid)  # the task's worker process up to its node's raylet
                while up > 1 and not _cmdline(up)[0].endswith(b"/raylet"):
                    chain.append(up)
                    up = _ppid(up)
                if up > 1:  # the node, whole: a worker whose raylet alone died still returns its result
                    for p in (up, *chain, pid):
                        os.kill(p, signal.SIGKILL)
                    return up
        time.sleep(0.2)
    return None
"""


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
    tmp = Path(tempfile.mkdtemp(prefix="rtnav-ray-", dir="/tmp"))  # short: Ray's socket paths must fit
    t0 = time.monotonic()
    try:
        env = {**os.environ, **({"RTNAV_KILL_WORKER": "1"} if kill else {})}
        script = CLUSTER.replace("exec(KILL_SOURCE)", KILL)
        done = subprocess.run(["unshare", "--net", "--pid", "--fork", "--mount-proc", sys.executable, "-c", script,
                               str(tmp), str(ray_out), str(local_out), *EVAL], capture_output=True, text=True,
                               timeout=500, env=env)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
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
