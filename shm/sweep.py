"""Remove `rtnav.` shared-memory objects whose creator is dead, and only those.

A segment records its creator (pid and start time) in its header; a semaphore carries its
creator's pid at the end of its name. Neither survives a SIGKILL on its own: this is the cleanup
that a start of the supervisor (or a test) runs, never relying on anyone having exited cleanly.

Pids are judged only inside the PID namespace that issued them. A segment whose header names
another namespace (a container, or `unshare --pid`, sharing this /dev/shm) is judged by the flock
its creator holds on the file while it lives (the kernel drops it at death, in any namespace), and
its semaphores go with it. Found when a Ray bench in its own PID namespace unlinked a live run's
segments.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import struct
import time

import posix_ipc

from shm.liveness import identity_alive, pid_namespace
from shm.names import PREFIX
from shm.segment import MAGIC, OFF_CREATOR, OFF_MAGIC, OFF_PIDNS

SHM_DIR = "/dev/shm"
UNFINISHED_GRACE_S = 2.0  # a segment without its magic yet may be a creator mid-initialisation


def list_objects(prefix: str = PREFIX) -> list[str]:
    """Names in /dev/shm of segments (`rtnav.*`) and semaphores (`sem.rtnav.*`) under `prefix`."""
    try:
        entries = os.listdir(SHM_DIR)
    except FileNotFoundError:
        return []
    return sorted(e for e in entries if e.startswith(prefix) or e.startswith("sem." + prefix))


def _segment_is_stale(path: str) -> bool:
    try:
        with open(path, "rb") as f:
            head = f.read(OFF_PIDNS + 8)
        age = time.time() - os.stat(path).st_mtime
    except (FileNotFoundError, PermissionError):  # gone, or another user's: not ours to judge
        return False
    if len(head) >= OFF_PIDNS + 8:
        ns = struct.unpack_from("<Q", head, OFF_PIDNS)[0]
        if ns and ns != pid_namespace():  # another namespace's pids mean nothing here: its flock
            return not _flock_held(path)  # (taken before the namespace is written: no grace needed)
    if len(head) < OFF_CREATOR + 8 or struct.unpack_from("<Q", head, OFF_MAGIC)[0] != MAGIC:
        creator = struct.unpack_from("<Q", head, OFF_CREATOR)[0] if len(head) >= OFF_CREATOR + 8 else 0
        if creator and identity_alive(creator):
            return False
        return age > UNFINISHED_GRACE_S
    return not identity_alive(struct.unpack_from("<Q", head, OFF_CREATOR)[0])


def _flock_held(path: str) -> bool:
    """Does a live process hold a flock on the file (the creator's shared one)?"""
    try:
        with open(path, "rb") as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(f, fcntl.LOCK_UN)
            return False
    except (FileNotFoundError, PermissionError):
        return True  # gone, or not ours: nothing to remove


def _semaphore_is_stale(entry: str, removed: list[str]) -> bool:
    """`sem.<segment>.<tag>.<pid>` goes with its segment: stale if this sweep removed the segment or
    there is none, kept while the segment is there (its creator may live in another PID namespace,
    where the pid means nothing here)."""
    parts = entry.split(".")
    if not parts[-1].isdigit():
        return True  # not a name this transport makes: no creator to wait for
    segment = ".".join(parts[1:-2])
    if segment in removed:
        return True
    # a creator makes its segment before its semaphores and unlinks them before it, so a semaphore
    # with no segment is an orphan whatever its pid says (in another namespace, pid 1 looks alive)
    return not os.path.exists(os.path.join(SHM_DIR, segment))


def sweep_stale(prefix: str = PREFIX) -> list[str]:
    """Unlink every stale object under `prefix`; returns the /dev/shm names removed. Objects this
    user may not remove (another user's) are left alone."""
    removed = []
    # segments first (`rtnav.` sorts before `sem.rtnav.`): a semaphore goes with its segment
    for entry in list_objects(prefix):
        with contextlib.suppress(posix_ipc.ExistentialError, posix_ipc.PermissionsError, PermissionError):
            if entry.startswith("sem."):
                if _semaphore_is_stale(entry, removed):
                    posix_ipc.unlink_semaphore("/" + entry[4:])
                    removed.append(entry)
            elif _segment_is_stale(os.path.join(SHM_DIR, entry)):
                posix_ipc.unlink_shared_memory("/" + entry)
                removed.append(entry)
    return removed
