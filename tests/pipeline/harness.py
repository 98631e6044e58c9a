"""Starting a real supervisor (`python -m pipeline run`) from a test, and finding what it left."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipeline.control import request
from pipeline.errors import UserError
from tests.pipeline.graphs import write_graph

_n = itertools.count()


class Pipeline:
    def __init__(self, tmp_path: Path, doc: dict[str, Any], duration: float | None = None, clock: str | None = None,
                 extra: list[str] | None = None):
        # The folder name starts the shm run id, so the test-wide leak check covers it.
        self.run_dir = tmp_path / f"pytest{os.getpid()}-p{next(_n)}"
        graph = write_graph(tmp_path, doc, f"{self.run_dir.name}.yaml")
        cmd = [sys.executable, "-m", "pipeline", "run", graph, "--out", str(self.run_dir)]
        if duration is not None:
            cmd += ["--duration", str(duration)]
        if clock is not None:
            cmd += ["--clock", clock]
        cmd += extra or []
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.output = ""

    @property
    def run_id(self) -> str:
        return json.loads((self.run_dir / "run.json").read_text())["run"]

    def status(self) -> dict[str, Any]:
        return request(self.run_dir, {"cmd": "status"}, timeout=5)

    def wait_running(self, timeout: float = 30, stages: list[str] | None = None) -> dict[str, Any]:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise AssertionError(f"supervisor exited early: {self.proc.communicate()}")
            try:
                st = self.status()
                wanted = stages or list(st["stages"])
                if all(st["stages"][s]["state"] == "running" for s in wanted):
                    return st
            except (UserError, OSError, json.JSONDecodeError):
                pass
            time.sleep(0.1)
        raise AssertionError(f"stages not running after {timeout} s")

    def wait_exit(self, timeout: float = 30) -> int:
        out, err = self.proc.communicate(timeout=timeout)
        self.output = out + err
        return self.proc.returncode

    def profile(self) -> dict[str, Any]:
        return json.loads((self.run_dir / "profile.json").read_text())

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


def processes_mentioning(text: str) -> list[int]:
    """Pids of live (non-zombie) processes whose command line mentions `text`."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
            with open(f"/proc/{entry}/stat", "rb") as f:
                state = f.read().rsplit(b")", 1)[1].split()[0]
        except OSError:
            continue
        if text in cmd and state not in (b"Z", b"X"):
            out.append(int(entry))
    return out


def wait_until(condition: Callable[[], Any], timeout: float, interval: float = 0.05) -> Any:
    """Poll `condition` until it returns something true (and return that); fail after `timeout` s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            value = condition()
        except (UserError, OSError, json.JSONDecodeError):  # a supervisor that is not answering yet
            value = None
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"condition not met within {timeout} s")


def step_starts_ms(run_dir: Path, stage: str) -> list[float]:
    """Start times (ms) of a stage's steps, from the run's trace.json."""
    trace = json.loads((run_dir / "trace.json").read_text())
    return sorted(e["ts"] / 1e3 for e in trace["traceEvents"] if e.get("ph") == "X" and e["name"] == stage)
