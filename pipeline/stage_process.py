"""Entry point of one stage's OS process: `python -m pipeline.stage_process SPEC.json`.

Spawned (never forked) by the supervisor. Before anything heavy is imported it sizes the thread
pools from the stage's `cpu`/`threads` settings and pins itself to its CPUs, so six processes do
not oversubscribe two cores. It asks the kernel for SIGKILL when the supervisor dies (and checks
its parent on every loop), so it never outlives a supervisor killed with SIGKILL.

Exit codes: 0 after a `stop` or `yield` command, 1 when the stage failed (traceback in its log).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
               "VECLIB_MAXIMUM_THREADS", "TORCH_NUM_THREADS")
PR_SET_PDEATHSIG = 1
PROJECT_ROOT = Path(__file__).resolve().parents[1]


def launch(spec_path: Path, log_path: Path, pass_fds: tuple[int, ...] = ()) -> subprocess.Popen[bytes]:
    """Start a stage's process on its spec (the supervisor's and the lockstep coordinator's way): its
    output into `log_path`, in a process group of its own, the project importable."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(PROJECT_ROOT), os.getcwd(), env.get("PYTHONPATH", "")) if p)
    with open(log_path, "wb") as log:
        return subprocess.Popen([sys.executable, "-m", "pipeline.stage_process", str(spec_path)],
                                stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env,
                                process_group=0, pass_fds=pass_fds)


def _limit_threads(threads: int, cpus: list[int] | None) -> None:
    for var in THREAD_VARS:
        os.environ[var] = str(threads)
    if cpus:
        os.sched_setaffinity(0, cpus)


def _die_with_parent(parent: int) -> None:
    """SIGKILL when the supervisor dies, whatever this process is doing (a model load, a long step,
    a C call): it owns no segment, and the next supervisor start sweeps the run's leftovers."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before prctl took effect
        sys.exit(0)


def main(spec_path: str) -> int:
    with open(spec_path) as f:
        spec = json.load(f)
    _limit_threads(spec["threads"], spec.get("cpu"))
    _die_with_parent(spec["supervisor_pid"])
    stop = {"signal": False}

    def on_signal(signum: int, frame: object) -> None:
        stop["signal"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    if spec["role"] == "lockstep":  # driven by the lockstep coordinator, step by step
        from pipeline.lockstep_host import host_lockstep

        return host_lockstep(spec)
    from pipeline.stage_host import host_stage  # heavy imports only after the thread limits are set

    return host_stage(spec, lambda: stop["signal"])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
