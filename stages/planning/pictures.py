"""The pictures the planner puts in its VLM requests, pure (numpy and OpenCV, no runtime).

verify (the seed paper's appendix, "Object memory and verification": "a target candidate is shown to
the VLM with an expanded red bounding box"): the frame the candidate was best seen in, scaled down to
fit the request ring's picture if it is larger (never cut), with the detection's box expanded by
`EXPAND_FRACTION` of its width and height on each side (at least `EXPAND_MIN_PX`; the paper gives no
factor, this one is ours) and clipped to the frame, drawn as a red (255, 0, 0) ring `LINE_PX` wide
whose outer edge is the expanded box: inside the ring every pixel is the frame's.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from stages.common import messages as m

EXPAND_FRACTION = 0.15
EXPAND_MIN_PX = 4
LINE_PX = 2
RED = (255, 0, 0)

Box = tuple[int, int, int, int]


def fit(rgb: np.ndarray, max_h: int, max_w: int) -> tuple[np.ndarray, float]:
    """`rgb` scaled down (area interpolation, aspect kept) to fit max_h x max_w, and the scale (1: as it was)."""
    h, w = rgb.shape[:2]
    scale = min(1.0, max_h / h, max_w / w)
    if scale >= 1.0:
        return np.ascontiguousarray(rgb, np.uint8), 1.0
    size = (max(1, min(max_w, round(w * scale))), max(1, min(max_h, round(h * scale))))
    return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA), scale


def expand_box(box: Sequence[float], w: int, h: int, scale: float = 1.0) -> Box:
    """A detection's (x1, y1, x2, y2) in frame pixels, scaled, expanded and clipped to a w x h picture,
    as inclusive integer pixel bounds."""
    x1, y1, x2, y2 = (float(v) * scale for v in box)
    mx = max(EXPAND_MIN_PX, EXPAND_FRACTION * (x2 - x1))
    my = max(EXPAND_MIN_PX, EXPAND_FRACTION * (y2 - y1))
    return (max(0, int(np.floor(x1 - mx))), max(0, int(np.floor(y1 - my))),
            min(w - 1, int(np.ceil(x2 + mx))), min(h - 1, int(np.ceil(y2 + my))))


def draw_box(rgb: np.ndarray, box: Box, color: tuple[int, int, int] = RED, line: int = LINE_PX) -> np.ndarray:
    """A copy of `rgb` with a ring `line` px wide drawn just inside the inclusive `box`."""
    out = rgb.copy()
    x1, y1, x2, y2 = box
    c = np.array(color, np.uint8)
    out[y1:min(y2 + 1, y1 + line), x1:x2 + 1] = c
    out[max(y1, y2 + 1 - line):y2 + 1, x1:x2 + 1] = c
    out[y1:y2 + 1, x1:min(x2 + 1, x1 + line)] = c
    out[y1:y2 + 1, max(x1, x2 + 1 - line):x2 + 1] = c
    return out


def verify_picture(frame: np.ndarray, box: Sequence[float], frame_id: int, max_h: int,
                   max_w: int) -> tuple[np.ndarray, m.VlmImage]:
    """The candidate's view as the VLM sees it: the frame fitted to max_h x max_w, the expanded box in red."""
    pic, scale = fit(frame, max_h, max_w)
    h, w = pic.shape[:2]
    b = expand_box(box, w, h, scale)
    return draw_box(pic, b), m.VlmImage(h=h, w=w, frame_id=frame_id, box=b, scale=round(scale, 6))


def into(buf_shape: tuple[int, int, int], pic: np.ndarray) -> np.ndarray:
    """The request ring's picture array: `pic` in its top-left corner, zeros elsewhere."""
    out = np.zeros(buf_shape, np.uint8)
    out[: pic.shape[0], : pic.shape[1]] = pic
    return out
