"""Ring behaviour in one process: order, per-reader cursors and drops, blocking with a timeout."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from shm import ArraySpec, MessageSpec, Ring, RingFullTimeout, SpecError

SPEC = MessageSpec((ArraySpec("x", "int64", (2,)),), meta_max=32)


def msg(i: int) -> dict[str, np.ndarray]:
    return {"x": np.array([i, -i], np.int64)}


def test_each_reader_gets_every_message_in_order(run_id: str) -> None:
    with Ring.create(run_id, "r", SPEC, depth=8) as ring:
        a, b = Ring.attach(run_id, "r"), Ring.attach(run_id, "r")
        for i in range(5):
            ring.write(msg(i))
        assert [int(a.read().arrays["x"][0]) for _ in range(5)] == [0, 1, 2, 3, 4]
        assert a.read() is None
        assert int(b.read().arrays["x"][0]) == 0 and b.pending() == 4
        a.close()
        b.close()


def test_overwrite_drops_oldest_and_counts_per_reader(run_id: str) -> None:
    with Ring.create(run_id, "r", SPEC, depth=4, policy="overwrite") as ring:
        slow, fast = Ring.attach(run_id, "r"), Ring.attach(run_id, "r")
        for i in range(10):
            ring.write(msg(i))
            assert int(fast.read().arrays["x"][0]) == i
        got = []
        while (m := slow.read()) is not None:
            got.append(int(m.arrays["x"][0]))
        assert got == [6, 7, 8, 9]
        assert (slow.drops, fast.drops) == (6, 0)
        slow.close()
        fast.close()


def test_block_policy_times_out_then_resumes_when_read(run_id: str) -> None:
    with Ring.create(run_id, "r", SPEC, depth=2, policy="block") as ring:
        reader = Ring.attach(run_id, "r")
        ring.write(msg(0))
        ring.write(msg(1))
        t0 = time.monotonic()
        with pytest.raises(RingFullTimeout, match="stayed full"):
            ring.write(msg(2), timeout=0.1)
        assert time.monotonic() - t0 >= 0.09
        threading.Timer(0.05, reader.read).start()
        ring.write(msg(2), timeout=2.0)  # woken by the reader's semaphore post
        got = [int(reader.read().arrays["x"][0]) for _ in range(2)]
        assert got == [1, 2] and reader.drops == 0
        reader.close()


def test_reader_waits_with_timeout(run_id: str) -> None:
    with Ring.create(run_id, "r", SPEC) as ring:
        reader = Ring.attach(run_id, "r")
        assert reader.read(timeout=0.03) is None
        threading.Timer(0.02, lambda: ring.write(msg(5))).start()
        m = reader.read(timeout=2.0)
        assert m is not None and int(m.arrays["x"][0]) == 5
        reader.close()


def test_bad_policy_is_refused(run_id: str) -> None:
    with pytest.raises(SpecError, match="policy 'drop'"):
        Ring.create(run_id, "r", SPEC, policy="drop")
