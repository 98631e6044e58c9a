"""The queue rules, pure (no clock of its own, no threads): what is expired, what is superseded,
what to serve next.

- A request past its `deadline_ns` is expired, whether waiting or being served: never served late.
- A newer `choose` of an episode supersedes every older `choose` of that episode (the planner
  wants a frontier for the map as it is now). A request of an older episode than the newest seen
  is superseded too (the planner has moved on).
- Order: `verify` first (the robot may be driving past the candidate), then `synonyms` (needed
  once, at episode start, before the detector's vocabulary is complete), then `choose` (the
  planner has its distance-and-heading fallback meanwhile); within a kind, oldest stamp first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stages.common.messages import VlmError, VlmRequestMeta

PRIORITY = {"verify": 0, "synonyms": 1, "choose": 2}


@dataclass
class Pending:
    request: VlmRequestMeta
    stamp_ns: int  # when the request was written (the ring's write time), monotonic ns
    image: np.ndarray | None = None  # the request's picture (RGB uint8, its used h x w), if it carries one


class RequestQueue:
    """Requests waiting to be served."""

    def __init__(self) -> None:
        self.waiting: list[Pending] = []
        self.newest_episode = -1

    def __len__(self) -> int:
        return len(self.waiting)

    def add(self, p: Pending) -> None:
        self.newest_episode = max(self.newest_episode, p.request.index)
        self.waiting.append(p)

    def drop(self, now_ns: int, newer: list[Pending] | None = None) -> list[tuple[Pending, VlmError]]:
        """Remove and return the waiting requests that must be answered with an error now."""
        out: list[tuple[Pending, VlmError]] = []
        keep: list[Pending] = []
        for p in self.waiting:
            why = dropped_because(p, now_ns, self.newest_episode, [*self.waiting, *(newer or [])])
            (out.append((p, why)) if why else keep.append(p))
        self.waiting = keep
        return out

    def pop_next(self) -> Pending | None:
        if not self.waiting:
            return None
        best = min(self.waiting, key=order_key)
        self.waiting.remove(best)
        return best


def order_key(p: Pending) -> tuple[int, int, int]:
    return PRIORITY[p.request.kind], p.stamp_ns, p.request.id


def dropped_because(p: Pending, now_ns: int, newest_episode: int, others: list[Pending]) -> VlmError | None:
    """`expired`, `superseded` or None (still worth serving) for a waiting or in-flight request."""
    r = p.request
    if now_ns >= r.deadline_ns:
        return "expired"
    if r.index < newest_episode:
        return "superseded"
    if r.kind == "choose" and any(supersedes(o, p) for o in others):
        return "superseded"
    return None


def supersedes(newer: Pending, older: Pending) -> bool:
    """Whether `newer` is a later `choose` of the same episode than `older`."""
    a, b = newer.request, older.request
    return (a.kind == "choose" and b.kind == "choose" and a.index == b.index and newer is not older
            and (newer.stamp_ns, a.id) > (older.stamp_ns, b.id))
