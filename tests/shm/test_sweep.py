"""sweep_stale removes the objects of dead creators and only those."""

from __future__ import annotations

import multiprocessing as mp
import subprocess
import sys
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


def test_sweep_leaves_a_live_creator_in_another_pid_namespace_alone(run_id: str) -> None:
    """`unshare --pid` shares /dev/shm with us, and its pids mean nothing here: its creator (pid 1
    or so inside) would be judged dead by pid and start time. Its segment must survive our sweep."""
    cmd = ["unshare", "--pid", "--fork", "--mount-proc", sys.executable, "-c", HOLD, run_id]
    try:
        child = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True, cwd=ROOT)
    except FileNotFoundError:
        pytest.skip("no unshare on this machine")
    try:
        line = child.stdout.readline()
        if line.strip() != "ready":
            err = child.stderr.read() if child.poll() is not None else ""
            if "Operation not permitted" in err:
                pytest.skip("a PID namespace needs root here")
            raise AssertionError(f"the namespaced creator did not start: {line!r} {err[-500:]}")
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
