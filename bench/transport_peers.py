"""Writers (spawned processes) and readers (the benchmark process) for each transport compared.

Every message carries its sequence number in its first and last 8 bytes, so each reader checks for
torn frames on every message, and its writer's monotonic stamp, so the reader measures one-way
latency: from the writer's stamp (taken when the frame is ready, before it is handed over) to the
moment the reader can use the data. CLOCK_MONOTONIC is shared by all processes on Linux.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shm import ArraySpec, MessageSpec, Ring, Slot

PERIOD_30HZ = 1 / 30
ZMQ_POOL = 8


def message_spec(nbytes: int) -> MessageSpec:
    """1.2 MB: one 640x480 RGBA frame; 2.4 MB: the frame plus 640x480 float32 depth."""
    arrays = [ArraySpec("rgb", "uint8", (480, 640, 4))]
    if nbytes > 1_300_000:
        arrays.append(ArraySpec("depth", "float32", (480, 640)))
    return MessageSpec(tuple(arrays), meta_max=64)


def make_frame(spec: MessageSpec) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {a.name: rng.integers(0, 255, a.shape).astype(a.dtype) for a in spec.arrays}


def mark(arrays: dict[str, np.ndarray], seq: int) -> None:
    words = arrays["rgb"].reshape(-1).view(np.uint64)
    words[0] = seq
    words[-1] = seq


def marked_seq(arrays: dict[str, np.ndarray]) -> int | None:
    """The sequence number the frame carries, or None if its two ends disagree (a torn frame)."""
    words = arrays["rgb"].reshape(-1).view(np.uint64)
    first, last = int(words[0]), int(words[-1])
    return first if first == last else None


def ticks(mode: str, start_at: float, end_at: float) -> Iterator[int]:
    """Write opportunities: a drift-free 30 Hz schedule, or back to back at full speed."""
    k = 0
    while True:
        if mode == "30hz":
            t = start_at + k * PERIOD_30HZ
            delay = t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        now = time.monotonic()
        if now >= end_at:
            return
        if now >= start_at:
            yield k
            k += 1
        else:
            time.sleep(min(0.001, start_at - now))


# ---- writers (each runs in its own spawned process) ------------------------------------------------
def write_slot(run: str, nbytes: int, mode: str, start_at: float, end_at: float, loan: bool) -> None:
    spec = message_spec(nbytes)
    slot = Slot.attach(run, "bench", spec, wait_s=10)
    frame = make_frame(spec)
    for k in ticks(mode, start_at, end_at):
        seq = k + 1
        if loan:  # the producer fills the frame in place: no copy on either side
            with slot.loan() as ln:
                mark(ln.arrays, seq)
        else:
            mark(frame, seq)
            slot.write(frame)
    slot.close()


def write_ring(run: str, nbytes: int, mode: str, start_at: float, end_at: float) -> None:
    spec = message_spec(nbytes)
    ring = Ring.attach(run, "bench", spec, reader=False, wait_s=10)
    frame = make_frame(spec)
    for k in ticks(mode, start_at, end_at):
        mark(frame, k + 1)
        ring.write(frame)
    ring.close()


def write_queue(q: Any, nbytes: int, mode: str, start_at: float, end_at: float) -> None:
    q.cancel_join_thread()
    frame = make_frame(message_spec(nbytes))
    for k in ticks(mode, start_at, end_at):
        mark(frame, k + 1)
        q.put((time.monotonic_ns(), frame))


def write_pipe(conn: Any, nbytes: int, mode: str, start_at: float, end_at: float) -> None:
    frame = make_frame(message_spec(nbytes))
    for k in ticks(mode, start_at, end_at):
        mark(frame, k + 1)
        conn.send((time.monotonic_ns(), frame))


def write_zmq(addr: str, nbytes: int, mode: str, start_at: float, end_at: float) -> None:
    import zmq

    ctx = zmq.Context()
    sock = ctx.socket(zmq.PUSH)
    sock.setsockopt(zmq.SNDHWM, 4)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(addr)
    # Zero-copy send: zmq reads the buffer after send returns, so a frame may be reused only once its
    # tracker says it is done. A pool of frames keeps the writer from waiting on each one.
    pool = [make_frame(message_spec(nbytes)) for _ in range(ZMQ_POOL)]
    trackers: list[Any] = [None] * ZMQ_POOL
    for k in ticks(mode, start_at, end_at):
        i = k % ZMQ_POOL
        if trackers[i] is not None:
            trackers[i].wait()
        frame = pool[i]
        mark(frame, k + 1)
        stamp = struct.pack("<Q", time.monotonic_ns())
        trackers[i] = sock.send_multipart([stamp, *frame.values()], copy=False, track=True)
    sock.close()
    ctx.term()


# ---- readers (in the benchmark process) ------------------------------------------------------------
@dataclass
class Received:
    latencies_us: list[float] = field(default_factory=list)
    torn: int = 0
    invalidated: int = 0  # borrows the reader was told not to trust (the writer came back)
    first_ns: int = 0
    last_ns: int = 0

    def add(self, now: int, write_ns: int, seq: int | None, count_from_ns: int) -> None:
        """Record one message: `now` was taken the moment its data became usable."""
        if write_ns < count_from_ns:
            return
        if seq is None:
            self.torn += 1
            return
        if not self.first_ns:
            self.first_ns = now
        self.last_ns = now
        self.latencies_us.append((now - write_ns) / 1e3)

    def rate_hz(self) -> float:
        n = len(self.latencies_us)
        span = (self.last_ns - self.first_ns) / 1e9
        return (n - 1) / span if n > 1 and span > 0 else 0.0


def read_slot(slot: Slot, borrow: bool, count_from_ns: int, end_at: float) -> Received:
    got = Received()
    last = 0
    while time.monotonic() < end_at:
        if not slot.wait(last, 0.1):
            continue
        if borrow:
            with slot.borrow(newer_than=last) as b:
                now = time.monotonic_ns()
                if b is None:
                    continue
                seq = marked_seq(b.arrays)
            last = b.seq
            if b.valid:  # views the writer overwrote meanwhile are reported, not counted as torn
                got.add(now, b.write_ns, seq, count_from_ns)
            else:
                got.invalidated += 1
        else:
            m = slot.read(newer_than=last)
            now = time.monotonic_ns()
            if m is None:
                continue
            last = m.seq
            got.add(now, m.write_ns, marked_seq(m.arrays), count_from_ns)
    return got


def read_ring(ring: Ring, count_from_ns: int, end_at: float) -> Received:
    got = Received()
    while time.monotonic() < end_at:
        m = ring.read(timeout=0.1)
        now = time.monotonic_ns()
        if m is not None:
            got.add(now, m.write_ns, marked_seq(m.arrays), count_from_ns)
    return got


def read_queue(q: Any, count_from_ns: int, end_at: float) -> Received:
    import queue

    got = Received()
    while time.monotonic() < end_at:
        try:
            write_ns, frame = q.get(timeout=0.1)
        except queue.Empty:
            continue
        got.add(time.monotonic_ns(), write_ns, marked_seq(frame), count_from_ns)
    return got


def read_pipe(conn: Any, count_from_ns: int, end_at: float) -> Received:
    got = Received()
    while time.monotonic() < end_at:
        if conn.poll(0.1):
            write_ns, frame = conn.recv()
            got.add(time.monotonic_ns(), write_ns, marked_seq(frame), count_from_ns)
    return got


def read_zmq(sock: Any, spec: MessageSpec, count_from_ns: int, end_at: float) -> Received:
    got = Received()
    while time.monotonic() < end_at:
        if not sock.poll(100):
            continue
        parts = sock.recv_multipart(copy=False)
        write_ns = struct.unpack("<Q", parts[0].buffer)[0]
        frame = {a.name: np.frombuffer(p.buffer, dtype=a.dtype).reshape(a.shape)
                 for a, p in zip(spec.arrays, parts[1:], strict=True)}
        got.add(time.monotonic_ns(), write_ns, marked_seq(frame), count_from_ns)
    return got


# ---- the floor of any blocking reader: a bare semaphore post and wake-up, no payload -------------------
def post_semaphore(sem_name: str, stamp_name: str, mode: str, start_at: float, end_at: float) -> None:
    import mmap

    import posix_ipc

    sem = posix_ipc.Semaphore(sem_name)
    seg = posix_ipc.SharedMemory(stamp_name)
    mm = mmap.mmap(seg.fd, 8)
    seg.close_fd()
    for _ in ticks(mode, start_at, end_at):
        struct.pack_into("<Q", mm, 0, time.monotonic_ns())
        sem.release()
    sem.close()
    mm.close()


def wait_semaphore(sem: Any, mm: Any, count_from_ns: int, end_at: float) -> Received:
    import posix_ipc

    got = Received()
    while time.monotonic() < end_at:
        try:
            sem.acquire(0.1)
        except posix_ipc.BusyError:
            continue
        now = time.monotonic_ns()
        got.add(now, struct.unpack_from("<Q", mm, 0)[0], 0, count_from_ns)
    return got
