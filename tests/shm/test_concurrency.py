"""Several processes at once: a full-speed writer and readers that check every byte they get."""

from __future__ import annotations

import multiprocessing as mp
import time

import pytest

from shm import Ring, Slot
from tests.shm.workers import pattern_spec, verify_reader, write_pattern

CTX = mp.get_context("spawn")
SECONDS = 3.0


def run_stress(kind: str, run: str, modes: list[str], depth: int = 3,
               policy: str = "overwrite") -> list[dict]:
    spec = pattern_spec()
    chan = (Slot.create(run, "s", spec, cells=depth) if kind == "slot"
            else Ring.create(run, "s", spec, depth=depth, policy=policy))
    with chan:
        out = CTX.Queue()
        stop_at = time.monotonic() + SECONDS + 2.0  # spawn start-up takes about a second
        readers = [CTX.Process(target=verify_reader, args=(kind, run, "s", m, stop_at, out)) for m in modes]
        for p in readers:
            p.start()
        time.sleep(1.5)  # readers attached (a ring reader starts at the newest message)
        writer = CTX.Process(target=write_pattern, args=(kind, run, "s", SECONDS))
        writer.start()
        stats = [out.get(timeout=30) for _ in readers]
        writer.join(10)
        for p in readers:
            p.join(10)
        assert writer.exitcode == 0 and all(p.exitcode == 0 for p in readers)
    return stats


def test_slot_never_tears_under_full_speed_writer(run_id: str) -> None:
    stats = run_stress("slot", run_id, ["read", "read", "borrow"])
    for s in stats:
        assert s["torn"] == 0, stats
        assert s["out_of_order"] == 0, stats
    # Nobody starves: each reader gets a steady stream, not a handful of frames.
    assert all(s["good"] >= 100 for s in stats), stats


@pytest.mark.parametrize("policy", ["overwrite", "block"])
def test_ring_never_tears_and_keeps_order(run_id: str, policy: str) -> None:
    stats = run_stress("ring", run_id, ["read", "read"], depth=4, policy=policy)
    for s in stats:
        assert s["torn"] == 0 and s["out_of_order"] == 0, stats
        assert s["gaps"] == s["drops"], stats  # every lost message is counted as a drop
        assert s["good"] >= 100, stats
        if policy == "block":
            assert s["drops"] == 0, stats
