"""sweep_stale removes the objects of dead creators and only those."""

from __future__ import annotations

import multiprocessing as mp

from shm import ArraySpec, MessageSpec, Slot, list_objects, sweep_stale

SPEC = MessageSpec((ArraySpec("a", "uint8", (8,)),), meta_max=16)
CTX = mp.get_context("spawn")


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
