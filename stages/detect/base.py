"""One interface for every detector backend: an RGB frame in, boxes, labels and scores out."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass
class FrameInput:
    """What a backend may look at. `instance`/`category` are the simulator's masks: only the
    `semantic` stand-in reads them; a real detector sees pixels only."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray | None = None  # (H, W) float32 metres
    instance: np.ndarray | None = None  # (H, W) int, 0 = nothing / structure
    category: np.ndarray | None = None  # (H, W) int, stages.common.categories.CATEGORY_ID
    key: tuple[int | str, ...] = ()  # which frame this is (episode, frame id): keys a stand-in's random draws


@dataclass
class Detections:
    """Per frame: boxes (N, 4) as x1, y1, x2, y2 in image pixels, scores (N,), labels (N,) str."""

    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    scores: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    labels: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.labels)

    def __post_init__(self) -> None:
        self.boxes = np.asarray(self.boxes, np.float32).reshape(-1, 4)
        self.scores = np.asarray(self.scores, np.float32).reshape(-1)
        if not (len(self.boxes) == len(self.scores) == len(self.labels)):
            raise ValueError(f"detections: {len(self.boxes)} boxes, {len(self.scores)} scores, "
                             f"{len(self.labels)} labels")

    def select(self, keep: np.ndarray | list[int]) -> Detections:
        idx = np.flatnonzero(keep) if np.asarray(keep).dtype == bool else np.asarray(keep, int)
        return Detections(self.boxes[idx], self.scores[idx], [self.labels[i] for i in idx])

    def of(self, labels: set[str] | frozenset[str]) -> Detections:
        return self.select(np.array([lab in labels for lab in self.labels], bool))


class Detector(Protocol):
    """A backend. `vocabulary` is what it can name: fixed for closed-set models, the queries for
    open-vocabulary ones (set by `set_queries`)."""

    name: str
    threshold: float

    @property
    def vocabulary(self) -> tuple[str, ...]: ...

    def set_queries(self, queries: list[str]) -> None: ...

    def detect(self, frame: FrameInput) -> Detections: ...


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise IoU of boxes a (N, 4) and b (M, 4), x1 y1 x2 y2."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.clip(rb - lt, 0, None).prod(-1)
    area_a = np.clip(a[:, 2:] - a[:, :2], 0, None).prod(-1)
    area_b = np.clip(b[:, 2:] - b[:, :2], 0, None).prod(-1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def boxes_of_instances(instance: np.ndarray, ids: list[int] | None = None) -> dict[int, np.ndarray]:
    """Tight box (x1, y1, x2, y2; x2/y2 exclusive) and pixel count of each instance id in a mask."""
    out: dict[int, np.ndarray] = {}
    present = np.unique(instance) if ids is None else np.asarray(ids)
    for i in present:
        if i == 0:
            continue
        rows, cols = np.nonzero(instance == i)
        if len(rows):
            out[int(i)] = np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1, len(rows)], np.float32)
    return out
