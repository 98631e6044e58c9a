"""The pixels of the objects' best views, kept by the mapper so that the planner can show the VLM the
frame a candidate was best seen in (`MapObject.best_view`, the objects message's `views` array).

A detection arrives after its frame (the detector's latency), so the newest `recent` frames are kept
by frame id; a frame that some object's best view names is moved to the kept set and stays while it
is named, at most `max_kept` of them (the first named, i.e. the caller's priority, win). A frame
that was not among the recent ones when its detection came in (the detector lagged more than
`recent` frames) is never kept: that object's view is then not carried (`row` -1) until a later
best view is.

`SectorLooks` keeps, per heading sector, the newest frame scaled down (the `looks` array): the
views towards the frontiers that the planner's `choose` panels are drawn from.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence

import cv2
import numpy as np


class FrameKeeper:
    def __init__(self, recent: int = 16, max_kept: int = 32):
        self.recent_max, self.max_kept = recent, max_kept
        self.recent: OrderedDict[int, np.ndarray] = OrderedDict()
        self.kept: dict[int, np.ndarray] = {}

    def add(self, frame_id: int, rgb: np.ndarray) -> None:
        """A new frame (copied: the caller's buffer may be reused)."""
        if frame_id in self.recent or frame_id in self.kept:
            return
        self.recent[frame_id] = np.array(rgb, np.uint8, copy=True)
        while len(self.recent) > self.recent_max:
            self.recent.popitem(last=False)

    def get(self, frame_id: int) -> np.ndarray | None:
        return self.kept.get(frame_id, self.recent.get(frame_id))

    def retain(self, named: Sequence[int]) -> None:
        """Keep the frames `named` (best views, highest priority first, repeats allowed), drop the other kept ones."""
        keep: dict[int, np.ndarray] = {}
        for f in named:
            if len(keep) >= self.max_kept:
                break
            if f in keep:
                continue
            rgb = self.get(f)
            if rgb is not None:
                keep[f] = rgb
        self.kept = keep

    def clear(self) -> None:
        self.recent.clear()
        self.kept.clear()


def fill_rows(buf: np.ndarray, rows: list[int | None], frames: Sequence[int], keeper: FrameKeeper) -> list[int | None]:
    """Write the kept frames `frames` into the rows of `buf` (V, H, W, 3), skipping rows that already
    hold that frame (`rows`: the frame id each row holds now); unused rows are zeroed. Returns the new `rows`."""
    out: list[int | None] = [None] * len(buf)
    for i in range(len(buf)):
        f = frames[i] if i < len(frames) else None
        if f is not None and rows[i] == f:
            out[i] = f
            continue
        rgb = keeper.get(f) if f is not None else None
        if rgb is None or rgb.shape != buf.shape[1:]:
            if rows[i] is not None:
                buf[i] = 0
            continue
        buf[i] = rgb
        out[i] = f
    return out


class SectorLooks:
    """The newest frame per heading sector (`n` sectors of 360/n deg, by the camera's yaw), scaled down
    to h x w: what the robot last saw in each direction, for the `choose` panels. Row i is sector i."""

    def __init__(self, n: int, h: int, w: int):
        self.n, self.h, self.w = n, h, w
        self.buf = np.zeros((n, h, w, 3), np.uint8)
        self.meta: list[dict | None] = [None] * n

    def add(self, frame_id: int, rgb: np.ndarray, pose: Sequence[float], hfov_deg: float, camera_y: float) -> None:
        x, z, yaw, pitch = (float(v) for v in pose[:4])
        i = int((yaw % (2 * np.pi)) / (2 * np.pi) * self.n) % self.n
        self.buf[i] = cv2.resize(np.asarray(rgb), (self.w, self.h), interpolation=cv2.INTER_AREA)
        self.meta[i] = {"frame_id": int(frame_id), "pose": (x, z, yaw, pitch), "hfov_deg": float(hfov_deg),
                        "camera_y": float(camera_y), "row": i}

    def looks(self) -> list[dict]:
        return [dict(v) for v in self.meta if v is not None]

    def clear(self) -> None:
        self.buf[:] = 0
        self.meta = [None] * self.n
