"""Names of the POSIX objects the transport creates: `/rtnav.<run>.<channel>` (contract)."""

from __future__ import annotations

import re

from shm.errors import SpecError

PREFIX = "rtnav."
_PART = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def segment_name(run: str, channel: str) -> str:
    for what, value in (("run", run), ("channel", channel)):
        if not isinstance(value, str) or not _PART.match(value):
            raise SpecError(f"{what} name {value!r}: expected 1-64 characters of letters, digits, '_' or '-'")
    return f"/{PREFIX}{run}.{channel}"


def semaphore_name(segment: str, tag: str, creator_pid: int) -> str:
    """A semaphore belonging to `segment`; the creator's pid ends the name so a sweep can judge it."""
    return f"{segment}.{tag}.{creator_pid}"
