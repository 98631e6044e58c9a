"""sweep_stale removes the objects of dead creators and only those."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from shm import ArraySpec, MessageSpec, Slot, list_objects, sweep_stale

SPEC = MessageSpec((ArraySpec("a", "uint8", (8,)),), meta_max=16)
CTX = mp.get_context("spawn")
ROOT = Path(__file__).parents[2]


def create_and_exit(run: str) -> None:
    Slot.create(run, "orphan", SPEC)  # exits without unlinking: what a crash leaves


def test_sweep_leaves_live_creators_alone(run_id: str) -> None:
    p = CTX.Process(target=create_and_exit, args=(run_id,))
    p.start()
    p.join(20)
    with Slot.create(run_id, "live", SPEC):
        before = list_objects(f"rtnav.{run_id}.")
        assert f"rtnav.{run_id}.orphan" in before and f"rtnav.{run_id}.live" in before
        removed = sweep_stale(f"rtnav.{run_id}.")
        assert all(".orphan" in r for r in removed) and f"rtnav.{run_id}.orphan" in removed
        left = list_objects(f"rtnav.{run_id}.")
        assert left and all(".live" in n for n in left)
        assert len(left) == len(before) - len(removed)
        reader = Slot.attach(run_id, "live", SPEC)
        reader.close()
    assert list_objects(f"rtnav.{run_id}.") == []


HOLD = """
import sys, time
from shm import ArraySpec, MessageSpec, Slot
with Slot.create(sys.argv[1], "elsewhere", MessageSpec((ArraySpec("a", "uint8", (8,)),), meta_max=16)):
    print("ready", flush=True)
    sys.stdin.readline()  # hold the segment until told
"""


def namespaced_creator(run_id: str) -> subprocess.Popen:
    """A process in a PID namespace of its own (`unshare --pid`; CI runs as root) that creates a
    slot, says `ready` and holds it until its stdin closes; skips where no namespace can be made."""
    cmd = ["unshare", "--pid", "--fork", "--kill-child", "--mount-proc", sys.executable, "-c", HOLD, run_id]
    try:
        child = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True, cwd=ROOT, start_new_session=True)
    except FileNotFoundError:
        pytest.skip("no unshare on this machine")
    timer = threading.Timer(30, child.kill)  # a creator that never says ready must not hang the suite
    timer.start()
    line = child.stdout.readline()
    timer.cancel()
    if line.strip() != "ready":
        child.kill()
        err = child.stderr.read()
        child.wait(20)
        if "Operation not permitted" in err:
            pytest.skip("a PID namespace needs root here")
        raise AssertionError(f"the namespaced creator did not start: {line!r} {err[-500:]}")
    return child


def test_sweep_leaves_a_live_creator_in_another_pid_namespace_alone(run_id: str) -> None:
    """`unshare --pid` shares /dev/shm with us, and its pids mean nothing here: its creator (pid 1
    or so inside) would be judged dead by pid and start time. Its segment must survive our sweep."""
    child = namespaced_creator(run_id)
    try:
        names = list_objects(f"rtnav.{run_id}.")
        assert f"rtnav.{run_id}.elsewhere" in names and any(n.startswith("sem.") for n in names)
        assert sweep_stale(f"rtnav.{run_id}.") == []
        assert list_objects(f"rtnav.{run_id}.") == names
        reader = Slot.attach(run_id, "elsewhere", SPEC)
        reader.close()
    finally:
        child.stdin.close()
        child.wait(20)
    assert list_objects(f"rtnav.{run_id}.") == []  # its creator unlinked them on leaving


def test_sweep_removes_what_a_killed_creator_in_another_pid_namespace_left(run_id: str) -> None:
    """The same creator killed with SIGKILL: its flock died with it, so the sweep here removes its
    segment and semaphores (nothing of a dead container's run stays in /dev/shm until reboot)."""
    child = namespaced_creator(run_id)
    names = list_objects(f"rtnav.{run_id}.")
    os.killpg(child.pid, signal.SIGKILL)
    child.wait(20)
    assert list_objects(f"rtnav.{run_id}.") == names  # what the crash left
    removed: list[str] = []
    deadline = time.monotonic() + 10  # the namespace's pid 1 dies just after `unshare` itself
    while not removed and time.monotonic() < deadline:
        removed = sweep_stale(f"rtnav.{run_id}.")
        time.sleep(0.05)
    assert sorted(removed) == names
    assert list_objects(f"rtnav.{run_id}.") == []
