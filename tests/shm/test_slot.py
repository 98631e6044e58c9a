"""Slot behaviour in one process: values, errors before any byte is written, borrow validity."""

from __future__ import annotations

import threading
import time

import numpy as np
import posix_ipc
import pytest

from shm import ArraySpec, ChannelNotFound, LayoutMismatch, MessageError, MessageSpec, Slot, SpecError
from shm.names import segment_name

SPEC = MessageSpec((ArraySpec("img", "uint8", (4, 6, 3)), ArraySpec("pose", "float64", (3,))), meta_max=64)


def frame(v: int) -> dict[str, np.ndarray]:
    return {"img": np.full((4, 6, 3), v % 256, np.uint8), "pose": np.array([v, v + 1, v + 2], np.float64)}


@pytest.fixture
def slot(run_id: str):
    with Slot.create(run_id, "cam", SPEC, cells=3) as s:
        yield s


def test_read_returns_newest_message(slot: Slot, run_id: str) -> None:
    reader = Slot.attach(run_id, "cam", SPEC)
    assert reader.read() is None
    for v in range(5):
        slot.write(frame(v), {"v": v}, sim_time=v / 30, frame_id=v)
    msg = reader.read()
    assert (msg.seq, msg.meta, msg.frame_id) == (5, {"v": 4}, 4)
    assert msg.sim_time == pytest.approx(4 / 30)
    np.testing.assert_array_equal(msg.arrays["pose"], [4, 5, 6])
    assert reader.read(newer_than=5) is None
    reader.close()


def test_read_copies(slot: Slot, run_id: str) -> None:
    reader = Slot.attach(run_id, "cam")
    slot.write(frame(1))
    msg = reader.read()
    for v in range(2, 6):
        slot.write(frame(v))
    assert int(msg.arrays["img"][0, 0, 0]) == 1
    reader.close()


def test_borrow_views_without_copy_and_reports_validity(slot: Slot, run_id: str) -> None:
    reader = Slot.attach(run_id, "cam")
    slot.write(frame(7))
    with reader.borrow() as b:
        assert not b.arrays["img"].flags.writeable
        assert int(b.arrays["img"][0, 0, 0]) == 7
        assert b.still_valid()
    assert b.valid is True
    with reader.borrow() as b:
        for v in range(8, 8 + 3):  # the writer comes back to the borrowed cell on the third write
            slot.write(frame(v))
    assert b.valid is False
    with reader.borrow(newer_than=reader.latest_seq()) as none:
        assert none is None
    reader.close()


def test_read_latest_refuses_old_data(slot: Slot, run_id: str) -> None:
    reader = Slot.attach(run_id, "cam")
    slot.write(frame(1), stamp_ns=time.monotonic_ns() - 500_000_000)
    assert reader.read_latest(max_age_ms=100) is None
    assert reader.read_latest(max_age_ms=1000) is not None
    slot.write(frame(2))
    assert reader.read_latest(max_age_ms=100).frame_id == 0
    reader.close()


def test_loan_fills_in_place(slot: Slot, run_id: str) -> None:
    reader = Slot.attach(run_id, "cam")
    with slot.loan() as loan:
        loan.arrays["img"][:] = 9
        loan.arrays["pose"][:] = [1, 2, 3]
        loan.meta = {"k": "v"}
        loan.frame_id = 3
        assert reader.read() is None  # not published until the block exits
    msg = reader.read()
    assert (msg.meta, msg.frame_id, int(msg.arrays["img"].sum())) == ({"k": "v"}, 3, 9 * 72)
    with pytest.raises(RuntimeError), slot.loan() as loan:
        raise RuntimeError("producer failed")
    assert reader.read().seq == 1  # a failed loan publishes nothing
    reader.close()


def test_bad_writes_are_refused_before_any_byte(slot: Slot, run_id: str) -> None:
    reader = Slot.attach(run_id, "cam")
    slot.write(frame(1))
    bad = frame(2)
    bad["img"] = bad["img"].astype(np.float32)
    with pytest.raises(MessageError, match="'img'"):
        slot.write(bad)
    with pytest.raises(MessageError, match="over the declared maximum"):
        slot.write(frame(3), {"x": "y" * 100})
    msg = reader.read()
    assert msg.seq == 1 and int(msg.arrays["img"][0, 0, 0]) == 1
    reader.close()


def test_attach_errors(slot: Slot, run_id: str) -> None:
    with pytest.raises(ChannelNotFound, match="'nope'"):
        Slot.attach(run_id, "nope")
    other = MessageSpec((ArraySpec("img", "uint8", (4, 6, 4)),), meta_max=64)
    with pytest.raises(LayoutMismatch, match="layout differs"):
        Slot.attach(run_id, "cam", other)
    with pytest.raises(SpecError, match="channel name"):
        Slot.attach(run_id, "bad/name")
    with pytest.raises(SpecError, match="one cell starves"):
        Slot.create(run_id, "one", SPEC, cells=1)


def test_wait_wakes_on_new_message(slot: Slot, run_id: str) -> None:
    reader = Slot.attach(run_id, "cam")
    t0 = time.monotonic()
    assert reader.wait(newer_than=0, timeout=0.05) is False
    assert time.monotonic() - t0 >= 0.045
    slot.write(frame(1))
    assert reader.wait(newer_than=0, timeout=1.0) is True
    reader.close()


def test_attach_waits_for_a_segment_opened_but_not_yet_sized(run_id: str) -> None:
    """The creator opens the file, then sizes it: an attacher in between saw 0 bytes and failed."""
    name = segment_name(run_id, "cam")
    empty = posix_ipc.SharedMemory(name, posix_ipc.O_CREX, mode=0o600)  # what create() has for an instant
    empty.close_fd()

    def create_for_real() -> None:
        time.sleep(0.2)
        posix_ipc.unlink_shared_memory(name)
        made.append(Slot.create(run_id, "cam", SPEC))

    made: list[Slot] = []
    creator = threading.Thread(target=create_for_real)
    creator.start()
    reader = Slot.attach(run_id, "cam", SPEC, wait_s=5)
    creator.join()
    made[0].write(frame(3))
    assert reader.read().seq == 1
    reader.close()
    with made[0]:
        pass


def test_attach_to_a_segment_that_stays_empty_is_one_line(run_id: str) -> None:
    name = segment_name(run_id, "cam")
    posix_ipc.SharedMemory(name, posix_ipc.O_CREX, mode=0o600).close_fd()
    try:
        with pytest.raises(LayoutMismatch, match=r"is 0 bytes, too small for an RTNav header"):
            Slot.attach(run_id, "cam", SPEC)
    finally:
        posix_ipc.unlink_shared_memory(name)
