"""Requests and clocks for the VLM tests."""

from __future__ import annotations

from stages.common import messages as m
from stages.vlm.queue import Pending

MS = 1_000_000  # ns


def request(id: int, kind: str = "verify", index: int = 0, deadline_ms: float = 1000, stamp_ms: float = 0,
            candidates: list[str] | None = None, points: list[tuple[float, float]] | None = None,
            target: str = "bed", text: str = "") -> Pending:
    if candidates is None:
        candidates = ["a bed, score 0.8, 2 m ahead"] if kind != "synonyms" else []
    if points is None:
        points = [(0.0, 0.0)] * len(candidates)
    meta = m.VlmRequestMeta(id=id, kind=kind, index=index, target=target, text=text, candidates=candidates,
                            points=points, deadline_ns=int(deadline_ms * MS))
    return Pending(meta, int(stamp_ms * MS))
