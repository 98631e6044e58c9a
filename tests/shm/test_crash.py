"""kill -9 of a writer: readers keep the last whole message, see the writer gone, sweep cleans up."""

from __future__ import annotations

import multiprocessing as mp
import os
import random
import signal
import time
from pathlib import Path

from shm import Ring, Slot, list_objects, sweep_stale
from tests.shm.workers import consistent, hold_loan_forever, pattern_spec, write_pattern

CTX = mp.get_context("spawn")
BIG = (2048, 2048)  # 4 MiB per message: each write takes a millisecond or more, easy to interrupt


def kill(p: mp.process.BaseProcess) -> None:
    os.kill(p.pid, signal.SIGKILL)
    p.join(10)
    assert p.exitcode == -signal.SIGKILL


def test_killed_inside_a_loan_leaves_last_complete_message(run_id: str, tmp_path: Path) -> None:
    ready = tmp_path / "ready"
    p = CTX.Process(target=hold_loan_forever, args=(run_id, "cam", 5, str(ready)))
    p.start()
    deadline = time.monotonic() + 20
    while not ready.exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    reader = Slot.attach(run_id, "cam", pattern_spec())
    assert reader.writer_alive()
    kill(p)
    assert not reader.writer_alive()
    msg = reader.read()
    assert msg.seq == 5 and consistent(5, msg.meta, msg.arrays)
    removed = sweep_stale(f"rtnav.{run_id}.")
    assert f"rtnav.{run_id}.cam" in removed
    assert list_objects(f"rtnav.{run_id}.") == []
    assert reader.read().seq == 5  # the mapping outlives the unlink
    reader.close()


def kill_mid_writes(kind: str, run_id: str) -> None:
    p = CTX.Process(target=write_pattern, args=(kind, run_id, "cam", 60.0, True, BIG, 3))
    p.start()
    spec = pattern_spec(BIG)
    try:
        reader = (Slot.attach(run_id, "cam", spec, wait_s=20) if kind == "slot"
                  else Ring.attach(run_id, "cam", spec, wait_s=20))
    except BaseException:  # no writer left running, nothing left in /dev/shm, whatever the failure
        kill(p)
        sweep_stale(f"rtnav.{run_id}.")
        raise
    deadline = time.monotonic() + 20
    while reader.seg.published() < 20 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(random.uniform(0.0, 0.05))
    kill(p)
    assert not reader.writer_alive()
    last = reader.seg.published()
    assert last >= 20
    if kind == "slot":
        msg = reader.read()
    else:
        while (m := reader.read()) is not None:
            msg = m
    assert msg.seq == last and consistent(last, msg.meta, msg.arrays)
    assert sweep_stale(f"rtnav.{run_id}.")
    assert list_objects(f"rtnav.{run_id}.") == []
    reader.close()


def test_slot_writer_killed_mid_write(run_id: str) -> None:
    for _ in range(3):
        kill_mid_writes("slot", run_id)


def test_ring_writer_killed_mid_write(run_id: str) -> None:
    kill_mid_writes("ring", run_id)
