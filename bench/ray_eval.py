"""`eval --ray` against a local eval of the same lockstep episodes, at scale. A Ray cluster on
127.0.0.1 (a head with no CPU of its own, two worker nodes of one CPU each) runs inside network and
PID namespaces of its own (`unshare --net --pid --fork --mount-proc`, the loopback interface alone
up: Ray cannot reach any other host, and the namespace's end ends every process Ray started) and a
/dev/shm of its own (a PID namespace must not share the runs' segments: SHM below). The
eval through Ray and a local eval of the same episodes run side by side; compared: `table.json`'s
agents, and each episode's records (`episodes.jsonl`, `decisions.jsonl`, `objects.jsonl`). With
--kill, one worker node is killed while it runs an episode: its task must run again on the other,
no episode lost, none repeated. Lockstep runs are deterministic, so any difference is a defect.

    python -m bench.ray_eval [--limit 30] [--kill] [--max-episode-s 10]

The agent is `rtnav-oracle.yaml` at 160x120 with flat shading and a short budget: the bench is of
the distribution, not the agent. Needs root (the namespaces) and `ray` (`pip install .[ray]`).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

EPISODES = "data/objectnav/val_mini/val_mini.json.gz"
RECORDS = ("episodes.jsonl", "decisions.jsonl", "objects.jsonl")

# SHM: a /dev/shm of the namespace's own. A run's start sweeps `rtnav.*` segments whose creator is
# dead, judged by pid and start time: across PID namespaces a live creator looks dead, so without it
# the runs in here would unlink the segments of runs outside (seen: a planner's `state` channel gone
# under a lockstep eval beside this bench), and the other way round.
#
# Runs inside the namespaces: loopback up, a token for Ray's authentication, the head and both
# workers, the eval through them; meanwhile the local eval of the same episodes (--chunk K: K
# episodes per run; an episode alone is the same as inside a list). Not `ray stop`: the namespace's
# end ends every process Ray started (a PID namespace dies with its first process).
CLUSTER = """
import os, secrets, subprocess, sys, threading, time
from pathlib import Path
exec(KILL_SOURCE)
tmp, out, ref, chunk, eval_cmd = Path(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5:]
subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
subprocess.run(["mount", "-t", "tmpfs", "-o", "mode=1777", "tmpfs", "/dev/shm"], check=True)  # see SHM below
(tmp / "token").write_text(secrets.token_hex(32))
os.environ.update(RAY_USAGE_STATS_ENABLED="0", RAY_AUTH_TOKEN_PATH=str(tmp / "token"))
t0 = time.monotonic()
local = subprocess.Popen([*eval_cmd, "--out", ref, "--chunk", chunk], stdout=subprocess.DEVNULL)
local_end = []
threading.Thread(target=lambda: (local.wait(), local_end.append(time.monotonic())), daemon=True).start()
ray = str(Path(sys.executable).parent / "ray")
node = ["--node-ip-address=127.0.0.1", "--disable-usage-stats", "--object-store-memory=80000000"]
subprocess.run([ray, "start", "--head", "--port=6391", "--num-cpus=0", "--include-dashboard=false",
                f"--temp-dir={tmp / 'r'}", *node], check=True, stdout=subprocess.DEVNULL)
for _ in range(2):  # one after the other: two starting at once race for the node's ports
    subprocess.run([ray, "start", "--address=127.0.0.1:6391", "--num-cpus=1", *node], check=True,
                   stdout=subprocess.DEVNULL)
t1 = time.monotonic()
done = subprocess.Popen([*eval_cmd, "--out", out, "--ray", "127.0.0.1:6391"], stdout=subprocess.DEVNULL)
killed = kill_a_worker_node() if os.environ.get("RTNAV_KILL_WORKER") else None
t2 = (done.wait(), time.monotonic())[1]
local_rc = local.wait()
while not local_end:
    time.sleep(0.01)
print(f"killed raylet {killed}" if killed else "", flush=True)
print(f"ray start {t1 - t0:.1f} s, eval through Ray {t2 - t1:.1f} s, local eval {local_end[0] - t0:.1f} s "
      f"(exit {local_rc})", flush=True)
sys.exit(done.returncode or local_rc)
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


def eval_command(limit: int, max_episode_s: float) -> list[str]:
    """The eval both sides run: `rtnav-oracle.yaml` in lockstep, real mode, small frames, short budget."""
    tiny = [f"stages.sim.params.max_episode_s={max_episode_s:g}", "stages.sim.params.width=160",
            "stages.sim.params.height=120", "stages.sim.params.shading=flat"]
    return [sys.executable, "-m", "pipeline", "eval", "--agent", "rtnav:real=profiles/rtnav-oracle.yaml",
            "--episodes", EPISODES, "--modes", "real", "--clock", "lockstep", "--limit", str(limit), "--seed", "1",
            *(a for s in tiny for a in ("--set", s))]


def run_cluster(ray_out: Path, local_out: Path, eval_cmd: list[str], local_chunk: int, kill: bool,
                timeout_s: float) -> subprocess.CompletedProcess[str]:
    """Both evals, the cluster's in its namespaces; what the cluster script printed."""
    tmp = Path(tempfile.mkdtemp(prefix="rtnav-ray-", dir="/tmp"))  # short: Ray's socket paths must fit
    env = {**os.environ, **({"RTNAV_KILL_WORKER": "1"} if kill else {})}
    try:
        return subprocess.run(["unshare", "--net", "--pid", "--fork", "--kill-child", "--mount-proc", sys.executable,
                               "-c", CLUSTER.replace("exec(KILL_SOURCE)", KILL), str(tmp), str(ray_out), str(local_out),
                               str(local_chunk), *eval_cmd], capture_output=True, text=True, timeout=timeout_s,
                              env=env)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _jsonl(path: Path) -> list[dict[str, Any]]:
    return [json.loads(s) for s in path.read_text().splitlines()] if path.exists() else []


def _runs(cell: Path) -> list[Path]:
    return sorted(p for p in cell.iterdir() if p.is_dir() and p.name.startswith("r"))


def compare(ray_out: Path, local_out: Path, agent: str = "rtnav", mode: str = "real") -> dict[str, Any]:
    """What the two folders say: episodes each, lost and repeated by Ray, which records differ, the
    nodes that ran Ray's runs, and whether the tables' agents are equal."""
    cell_r, cell_l = ray_out / agent / mode, local_out / agent / mode
    by_ray = {n: [r for run in _runs(cell_r) for r in _jsonl(run / n)] for n in RECORDS}
    local = {n: [r for run in _runs(cell_l) for r in _jsonl(run / n)] for n in RECORDS}
    planned = [r["episode_id"] for r in local["episodes.jsonl"]]
    counts = Counter(r["episode_id"] for r in by_ray["episodes.jsonl"])
    markers = [json.loads(p.read_text()) for p in sorted(cell_r.glob("r*.json"))]
    tr, tl = (json.loads((o / "table.json").read_text()) for o in (ray_out, local_out))
    return {"episodes_local": len(planned), "episodes_ray": sum(counts.values()),
            "lost": [e for e in planned if e not in counts], "repeated": sorted(e for e, k in counts.items() if k > 1),
            "records_differ": [n for n in RECORDS if by_ray[n] != local[n]],
            "runs_not_done": [m.get("episodes") for m in markers if m.get("state") != "done"],
            "ray_nodes": len({m.get("ray_node") for m in markers}), "tables_equal": tr["agents"] == tl["agents"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--limit", type=int, default=30, help="episodes of val_mini (default 30)")
    ap.add_argument("--kill", action="store_true", help="kill one worker node while it runs an episode")
    ap.add_argument("--max-episode-s", type=float, default=10.0, help="each episode's budget in virtual s")
    ap.add_argument("--local-chunk", type=int, default=2, help="episodes per run of the local eval")
    ap.add_argument("--out", type=Path, default=None, help="keep both eval folders here (default: a temp folder)")
    args = ap.parse_args()
    if not Path(EPISODES).exists():
        sys.exit(f"error: {EPISODES} is missing (make data)")
    if os.geteuid() != 0 or shutil.which("unshare") is None or shutil.which("ip") is None:
        sys.exit("error: needs root with unshare and ip (the cluster runs in a network namespace of its own)")
    out = args.out or Path(tempfile.mkdtemp(prefix="ray-eval-"))
    t0 = time.monotonic()
    done = run_cluster(out / "ray", out / "local", eval_command(args.limit, args.max_episode_s), args.local_chunk,
                       args.kill, timeout_s=3600)
    if done.returncode != 0:
        sys.exit(f"error: the evals failed (exit {done.returncode}): {(done.stdout + done.stderr)[-2000:]}")
    print("\n".join(s for s in done.stdout.splitlines() if s.strip()))
    result = {**compare(out / "ray", out / "local"), "kill": args.kill, "wall_s": round(time.monotonic() - t0, 1),
              "folders": str(out)}
    print(json.dumps(result))
    ok = (not result["lost"] and not result["repeated"] and not result["records_differ"] and result["tables_equal"]
          and result["episodes_ray"] == result["episodes_local"] == args.limit)
    print(f"{'same' if ok else 'DIFFERENT'}: {result['episodes_ray']} episodes through Ray, "
          f"{result['episodes_local']} local; lost {len(result['lost'])}, repeated {len(result['repeated'])}; "
          f"records differ: {result['records_differ'] or 'none'}; tables equal: {result['tables_equal']}")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
