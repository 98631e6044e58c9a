"""A named POSIX shared-memory segment holding one channel: header page, reader table, cells.

Page 0 is the header: magic, kind, the creator's and the writer's identities (pid + start time),
the layout as JSON, the published sequence number, a bitmask of readers waiting for a wake-up, and
the creator's PID namespace (a sweep judges the creator by its pid only inside that namespace: a
container sharing /dev/shm with its own pids must not take a live creator for a dead one). The
creator also holds a shared `flock` on the segment's file while it has the segment open: the
kernel drops it when the creator dies, in any namespace, so a sweep elsewhere can tell.
Then a table of reader entries (identity, cursor, drop count), one POSIX semaphore each for
wake-ups. Cells follow from 4096.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import mmap
import os
import time
from typing import Any

import posix_ipc

from shm.atomic import compare_exchange, fetch_and, fetch_or, load_acquire, load_seq_cst, store_release
from shm.errors import ChannelNotFound, LayoutMismatch, ReadersFull, SpecError, WriterConflict
from shm.layout import CellLayout, MessageSpec
from shm.liveness import identity_alive, identity_pid, pid_namespace, self_word
from shm.names import segment_name, semaphore_name

MAGIC = int.from_bytes(b"RTNAVSH1", "little")
(OFF_MAGIC, OFF_KIND, OFF_CREATOR, OFF_WRITER, OFF_LAYOUT_LEN, OFF_PUBLISHED, OFF_WRITER_WAITING,
 OFF_WAITERS, OFF_PIDNS) = (0, 8, 16, 24, 32, 40, 48, 56, 64)
OFF_LAYOUT = 128
LAYOUT_MAX = 2048 - OFF_LAYOUT
OFF_READERS = 2048
READER_ENTRY = 64
MAX_READERS = (4096 - OFF_READERS) // READER_ENTRY  # 32: one bit each in the waiters mask
MASK64 = (1 << 64) - 1
R_IDENT, R_CURSOR, R_DROPS = 0, 8, 16
OFF_CELLS = 4096
KINDS = {"slot": 1, "ring": 2}


class Segment:
    """One channel's mapped segment. Create it once (owner), attach to it from any process."""

    def __init__(self, name: str, channel: str, mm: mmap.mmap, layout_doc: dict[str, Any], owner: bool):
        self.name = name
        self.channel = channel
        self.mm = mm
        self.doc = layout_doc
        self.owner = owner
        self.spec = MessageSpec.from_dict(layout_doc["spec"])
        self.layout = CellLayout.of(self.spec)
        self.kind: str = layout_doc["kind"]
        self.cells: int = layout_doc["cells"]
        self.max_readers: int = layout_doc["max_readers"]
        self.policy: str = layout_doc.get("policy", "overwrite")
        self.creator = load_acquire(mm, OFF_CREATOR)
        self._sems: dict[str, posix_ipc.Semaphore] = {}
        self._rsems: list[posix_ipc.Semaphore | None] = [None] * self.max_readers
        self._lock_fd: int | None = None  # the creator's flocked fd (create only)
        self.closed = False

    # ---- creation and attachment -------------------------------------------------------------
    @classmethod
    def create(cls, run: str, channel: str, kind: str, spec: MessageSpec, cells: int,
               max_readers: int = 8, policy: str = "overwrite") -> Segment:
        name = segment_name(run, channel)
        if kind not in KINDS:
            raise SpecError(f"channel {channel!r}: kind {kind!r}, expected slot or ring")
        if not 1 <= max_readers <= MAX_READERS:
            raise SpecError(f"channel {channel!r}: max_readers {max_readers}, expected 1..{MAX_READERS}")
        if not isinstance(cells, int) or not 2 <= cells <= 1024:
            raise SpecError(f"channel {channel!r}: {cells!r} cells, expected 2..1024 "
                            "(one cell starves readers of a fast writer)")
        doc = {"version": 1, "kind": kind, "spec": spec.to_dict(), "cells": cells,
               "max_readers": max_readers, "policy": policy}
        blob = json.dumps(doc, sort_keys=True).encode()
        if len(blob) > LAYOUT_MAX:
            raise SpecError(f"channel {channel!r}: layout description is {len(blob)} bytes, "
                            f"over {LAYOUT_MAX}")
        size = OFF_CELLS + cells * CellLayout.of(spec).size
        try:
            shm = posix_ipc.SharedMemory(name, posix_ipc.O_CREX, mode=0o600, size=size)
        except posix_ipc.ExistentialError as exc:
            raise SpecError(f"channel {channel!r}: segment {name} already exists") from exc
        try:
            mm = mmap.mmap(shm.fd, shm.size)
            lock_fd = os.dup(shm.fd)  # our own fd for the flock, held until close(): see the docstring
            fcntl.flock(lock_fd, fcntl.LOCK_SH)
        except BaseException:
            posix_ipc.unlink_shared_memory(name)
            raise
        finally:
            shm.close_fd()
        me = self_word()
        store_release(mm, OFF_PIDNS, pid_namespace())  # after the flock: a sweep that reads a namespace finds it held
        store_release(mm, OFF_CREATOR, me)
        sem_names = [semaphore_name(name, f"r{i}", identity_pid(me)) for i in range(max_readers)]
        sem_names.append(semaphore_name(name, "w", identity_pid(me)))
        created = []
        try:
            for s in sem_names:
                posix_ipc.Semaphore(s, posix_ipc.O_CREX, mode=0o600, initial_value=0).close()
                created.append(s)
        except BaseException:
            for s in created:
                posix_ipc.unlink_semaphore(s)
            posix_ipc.unlink_shared_memory(name)
            mm.close()
            os.close(lock_fd)
            raise
        store_release(mm, OFF_KIND, KINDS[kind])
        store_release(mm, OFF_LAYOUT_LEN, len(blob))
        mm[OFF_LAYOUT : OFF_LAYOUT + len(blob)] = blob
        store_release(mm, OFF_MAGIC, MAGIC)  # last: the segment is complete from here on
        seg = cls(name, channel, mm, doc, owner=True)
        seg._lock_fd = lock_fd
        return seg

    @classmethod
    def attach(cls, run: str, channel: str, kind: str | None = None,
               spec: MessageSpec | None = None, wait_s: float = 0.0) -> Segment:
        """Map an existing channel; with `spec` or `kind`, refuse one whose layout differs."""
        name = segment_name(run, channel)
        deadline = time.monotonic() + wait_s
        sized_by: float | None = None  # the creator opens the file, then sizes it: allow it a second
        while True:
            try:
                shm = posix_ipc.SharedMemory(name)
            except posix_ipc.ExistentialError as exc:
                if time.monotonic() >= deadline:
                    raise ChannelNotFound(f"channel {channel!r}: no shared-memory segment {name}") from exc
                time.sleep(0.005)
                continue
            try:
                size = shm.size
                if size >= OFF_CELLS:
                    mm = mmap.mmap(shm.fd, size)
                    break
            finally:
                shm.close_fd()
            sized_by = sized_by if sized_by is not None else max(deadline, time.monotonic() + 1.0)
            if time.monotonic() >= sized_by:
                raise LayoutMismatch(f"channel {channel!r}: segment {name} is {size} bytes, "
                                     "too small for an RTNav header")
            time.sleep(0.005)
        for _ in range(200):  # the creator may be a few microseconds from finishing its header
            if load_acquire(mm, OFF_MAGIC) == MAGIC:
                break
            time.sleep(0.005)
        else:
            mm.close()
            raise LayoutMismatch(f"channel {channel!r}: segment {name} has no RTNav header")
        n = load_acquire(mm, OFF_LAYOUT_LEN)
        doc = json.loads(bytes(mm[OFF_LAYOUT : OFF_LAYOUT + n]))
        if kind is not None and doc["kind"] != kind:
            mm.close()
            raise LayoutMismatch(f"channel {channel!r}: is a {doc['kind']}, expected a {kind}")
        if spec is not None and doc["spec"] != spec.to_dict():
            mm.close()
            raise LayoutMismatch(f"channel {channel!r}: layout differs: expected {spec.to_dict()}, "
                                 f"segment has {doc['spec']}")
        return cls(name, channel, mm, doc, owner=False)

    # ---- geometry ------------------------------------------------------------------------------
    def cell_base(self, index: int) -> int:
        return OFF_CELLS + index * self.layout.size

    # ---- writer role ---------------------------------------------------------------------------
    def claim_writer(self) -> None:
        """Take the single-writer role; a live other writer is an error, a dead one is replaced."""
        me = self_word()
        while True:
            cur = load_acquire(self.mm, OFF_WRITER)
            if cur == me:
                return
            if cur != 0 and identity_alive(cur):
                raise WriterConflict(f"channel {self.channel!r}: process {identity_pid(cur)} is "
                                     "already its writer")
            if compare_exchange(self.mm, OFF_WRITER, cur, me):
                return

    def release_writer(self) -> None:
        compare_exchange(self.mm, OFF_WRITER, self_word(), 0)

    def writer_alive(self) -> bool:
        return identity_alive(load_acquire(self.mm, OFF_WRITER))

    # ---- published sequence ------------------------------------------------------------------
    def published(self) -> int:
        return load_acquire(self.mm, OFF_PUBLISHED)

    # ---- reader entries --------------------------------------------------------------------------
    def reader_offset(self, index: int) -> int:
        return OFF_READERS + index * READER_ENTRY

    def claim_reader(self) -> int:
        me = self_word()
        for i in range(self.max_readers):
            off = self.reader_offset(i)
            cur = load_acquire(self.mm, off + R_IDENT)
            if (cur == 0 or not identity_alive(cur)) and compare_exchange(self.mm, off + R_IDENT, cur, me):
                store_release(self.mm, off + R_DROPS, 0)
                return i
        raise ReadersFull(f"channel {self.channel!r}: all {self.max_readers} reader entries are taken")

    def release_reader(self, index: int) -> None:
        compare_exchange(self.mm, self.reader_offset(index) + R_IDENT, self_word(), 0)

    def live_readers(self) -> list[int]:
        """Indices of reader entries held by live processes; entries of dead ones are freed."""
        out = []
        for i in range(self.max_readers):
            off = self.reader_offset(i)
            cur = load_acquire(self.mm, off + R_IDENT)
            if cur == 0:
                continue
            if identity_alive(cur):
                out.append(i)
            else:
                compare_exchange(self.mm, off + R_IDENT, cur, 0)
        return out

    def semaphore(self, tag: str) -> posix_ipc.Semaphore:
        sem = self._sems.get(tag)
        if sem is None:
            sem = posix_ipc.Semaphore(semaphore_name(self.name, tag, identity_pid(self.creator)))
            self._sems[tag] = sem
        return sem

    def _reader_sem(self, index: int) -> posix_ipc.Semaphore:
        sem = self._rsems[index]
        if sem is None:
            sem = self._rsems[index] = self.semaphore(f"r{index}")
        return sem

    def wake(self, waiters: int) -> None:
        """Post the semaphore of every reader whose bit is set in `waiters` (taken by the writer)."""
        while waiters:
            low = waiters & -waiters
            self._reader_sem(low.bit_length() - 1).release()
            waiters ^= low

    def wait_published(self, index: int, at_least: int, timeout: float) -> bool:
        """Block reader `index` until message `at_least` is published or `timeout` s pass; no polling.

        The reader sets its bit, then re-checks; the writer publishes, then takes the bitmask. Both
        are sequentially consistent, so either the reader sees the message or the writer sees the bit.
        """
        mm = self.mm
        if load_acquire(mm, OFF_PUBLISHED) >= at_least:
            return True
        bit = 1 << index
        sem = self._reader_sem(index)
        deadline = time.monotonic() + timeout
        while True:
            fetch_or(mm, OFF_WAITERS, bit)
            if load_seq_cst(mm, OFF_PUBLISHED) >= at_least:
                fetch_and(mm, OFF_WAITERS, ~bit & MASK64)
                return True
            left = deadline - time.monotonic()
            try:
                if left <= 0:
                    raise posix_ipc.BusyError
                sem.acquire(left)
            except posix_ipc.BusyError:
                fetch_and(mm, OFF_WAITERS, ~bit & MASK64)
                return load_acquire(mm, OFF_PUBLISHED) >= at_least
            # Posted: the writer took our bit. (A stale post from an earlier timeout loops again.)
            if load_acquire(mm, OFF_PUBLISHED) >= at_least:
                return True

    # ---- teardown ----------------------------------------------------------------------------
    def close(self) -> None:
        """Unmap (if no numpy view still holds the mapping) and close semaphores; idempotent."""
        if self.closed:
            return
        self.closed = True
        for sem in self._sems.values():
            sem.close()
        self._sems.clear()
        self._rsems = [None] * self.max_readers
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # drops the flock
            self._lock_fd = None
        with contextlib.suppress(BufferError):  # a live borrowed view keeps the map until GC
            self.mm.close()

    def unlink(self) -> None:
        """Remove the segment and its semaphores from /dev/shm (owner only; mappings stay valid)."""
        pid = identity_pid(self.creator)
        tags = [f"r{i}" for i in range(self.max_readers)] + ["w"]
        for tag in tags:
            with contextlib.suppress(posix_ipc.ExistentialError):
                posix_ipc.unlink_semaphore(semaphore_name(self.name, tag, pid))
        with contextlib.suppress(posix_ipc.ExistentialError):
            posix_ipc.unlink_shared_memory(self.name)
