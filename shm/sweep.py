"""Remove `rtnav.` shared-memory objects whose creator is dead, and only those.

A segment records its creator (pid and start time) in its header; a semaphore carries its
creator's pid at the end of its name. Neither survives a SIGKILL on its own: this is the cleanup
that a start of the supervisor (or a test) runs, never relying on anyone having exited cleanly.

Pids are judged only inside the PID namespace that issued them: a segment whose header names
another namespace (a container, or `unshare --pid`, sharing this /dev/shm) is left alone, and so
are its semaphores. Found when a Ray bench in its own PID namespace unlinked a live run's segments.
"""

from __future__ import annotations

import contextlib
import os
import struct
import time

import posix_ipc

from shm.liveness import identity_alive, is_alive, pid_namespace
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
        if ns and ns != pid_namespace():  # another namespace's pids: not ours to judge (0: unknown)
            return False
    if len(head) < OFF_CREATOR + 8 or struct.unpack_from("<Q", head, OFF_MAGIC)[0] != MAGIC:
        creator = struct.unpack_from("<Q", head, OFF_CREATOR)[0] if len(head) >= OFF_CREATOR + 8 else 0
        if creator and identity_alive(creator):
            return False
        return age > UNFINISHED_GRACE_S
    return not identity_alive(struct.unpack_from("<Q", head, OFF_CREATOR)[0])


def _semaphore_is_stale(entry: str) -> bool:
    """`sem.<segment>.<tag>.<pid>`: stale when its creator is dead, unless its segment is still
    there and not stale (its creator lives in another PID namespace, where this pid means nothing)."""
    parts = entry.split(".")
    if not parts[-1].isdigit():
        return True  # not a name this transport makes: no creator to wait for
    if is_alive(int(parts[-1]), 0):
        return False
    segment = os.path.join(SHM_DIR, ".".join(parts[1:-2]))
    return not os.path.exists(segment) or _segment_is_stale(segment)


def sweep_stale(prefix: str = PREFIX) -> list[str]:
    """Unlink every stale object under `prefix`; returns the /dev/shm names removed. Objects this
    user may not remove (another user's) are left alone."""
    removed = []
    for entry in list_objects(prefix):
        with contextlib.suppress(posix_ipc.ExistentialError, posix_ipc.PermissionsError, PermissionError):
            if entry.startswith("sem."):
                if _semaphore_is_stale(entry):
                    posix_ipc.unlink_semaphore("/" + entry[4:])
                    removed.append(entry)
            elif _segment_is_stale(os.path.join(SHM_DIR, entry)):
                posix_ipc.unlink_shared_memory("/" + entry)
                removed.append(entry)
    return removed
