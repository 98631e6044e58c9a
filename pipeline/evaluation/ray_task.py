"""The body of an eval's Ray task (`pipeline.evaluation.ray_runner`), on a worker node: one planned
run's `pipeline run` into a scratch folder, the folder back as a tar.gz. Standard library only: the
driver sends this module by value, so a worker needs no import path set to the project.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from typing import Any

PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # pragma: no cover (runs in the child before exec)
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def _node() -> str:
    """The Ray node this runs on (its id), or the host's name outside a Ray worker."""
    ray = sys.modules.get("ray")  # a Ray worker has it imported; nothing else pays for the import
    try:
        return str(ray.get_runtime_context().get_node_id()) if ray is not None else os.uname().nodename
    except (RuntimeError, AttributeError):
        return os.uname().nodename


def run_remote(command: list[str], name: str, cwd: str) -> dict[str, Any]:
    """The task's body, on a worker: the local runner's command into a scratch folder; the folder
    comes back as a tar.gz (its top folder `name`), with the exit code and the output."""
    scratch = Path(tempfile.mkdtemp(prefix="rtnav-ray-"))
    try:
        run_dir = scratch / name
        cmd = [sys.executable, *command[1:]]
        cmd[cmd.index("--out") + 1] = str(run_dir)
        done = subprocess.run(cmd, cwd=cwd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, preexec_fn=_die_with_parent, check=False)
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w:gz") as tar:
            if run_dir.exists():
                tar.add(run_dir, arcname=name)
        return {"rc": done.returncode, "log": done.stdout.decode(errors="replace").replace(str(run_dir), "{RUN_DIR}"),
                "tar": buf.getvalue(), "node": _node()}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
