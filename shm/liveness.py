"""Is a process still the one that wrote its pid? (pid plus start time, so a reused pid is dead.)"""

from __future__ import annotations

import os


def process_start_time(pid: int) -> int | None:
    """Start time of `pid` in clock ticks since boot, or None if no such live process.

    A zombie (killed but not yet reaped) counts as dead: it will never write again.
    """
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read()
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    # The command name is in parentheses and may contain spaces: split after the last ')'.
    fields = stat[stat.rindex(b")") + 2 :].split()
    if fields[0] in (b"Z", b"X"):
        return None
    return int(fields[19])


def is_alive(pid: int, start_time: int) -> bool:
    """True while the process `pid` that started at `start_time` runs (0 start time: pid only)."""
    if pid <= 0:
        return False
    st = process_start_time(pid)
    if st is None:
        return False
    return start_time == 0 or st == start_time


_SELF: tuple[int, int] | None = None


def pid_namespace() -> int:
    """This process's PID namespace (the inode of /proc/self/ns/pid; 0 where unreadable). Pids and
    the liveness judged from them mean something only inside the namespace that issued them."""
    try:
        return os.stat("/proc/self/ns/pid").st_ino
    except OSError:
        return 0


def self_identity() -> tuple[int, int]:
    """(pid, start time) of this process, refreshed after a fork."""
    global _SELF
    pid = os.getpid()
    if _SELF is None or _SELF[0] != pid:
        _SELF = (pid, process_start_time(pid) or 0)
    return _SELF


# A process identity packed in one 64-bit word, so it can be claimed with a single compare-exchange:
# pid in the low 22 bits (Linux's PID_MAX_LIMIT is 2**22), start time in clock ticks above.
PID_BITS = 22


def pack_identity(pid: int, start_time: int) -> int:
    return (start_time << PID_BITS) | pid


def identity_alive(word: int) -> bool:
    return word != 0 and is_alive(word & ((1 << PID_BITS) - 1), word >> PID_BITS)


def identity_pid(word: int) -> int:
    return word & ((1 << PID_BITS) - 1)


def self_word() -> int:
    return pack_identity(*self_identity())
