"""The pictures the planner puts in its VLM requests, pure (numpy and OpenCV, no runtime).

verify (the seed paper's appendix, "Object memory and verification": "a target candidate is shown to
the VLM with an expanded red bounding box"): the frame the candidate was best seen in, scaled down to
fit the request ring's picture if it is larger (never cut), with the detection's box expanded by
`EXPAND_FRACTION` of its width and height on each side (at least `EXPAND_MIN_PX`; the paper gives no
factor, this one is ours) and clipped to the frame, drawn as a red (255, 0, 0) ring `LINE_PX` wide
whose outer edge is the expanded box: inside the ring every pixel is the frame's.

choose (the paper: "for each frontier, the planner retrieves its latest associated RGB observation
and marks the frontier location using a red line indicating the center of the frontier and arrow
pointing towards the unexplored direction"; its prompt: "each numbered panel is an independent
candidate"): one panel per candidate frontier, from the newest look (the mapper's newest frame per
heading sector) whose field of view holds the frontier's direction, else the nearest one with the
arrow pointing off its side; a red vertical line at the frontier's direction, a red arrow from the
panel's bottom centre into that direction, the candidate's number (1..n) in red; the
panels row-major in a grid fitted to the request's picture.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from stages.common import messages as m
from stages.common.camera import intrinsics
from stages.common.robot import heading_to, wrap
from stages.mapping.projection import camera_rotation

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


def expand_box(box: Sequence[float], w: int, h: int, scale: float = 1.0,
               fraction: float = EXPAND_FRACTION) -> Box:
    """A detection's (x1, y1, x2, y2) in frame pixels, scaled, expanded by `fraction` of its width and
    height on each side (at least EXPAND_MIN_PX) and clipped to a w x h picture, as inclusive integer
    pixel bounds. The visual verifier (stages.verify.look) crops with the same box."""
    x1, y1, x2, y2 = (float(v) * scale for v in box)
    mx = max(EXPAND_MIN_PX, fraction * (x2 - x1))
    my = max(EXPAND_MIN_PX, fraction * (y2 - y1))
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


# ---- choose: one numbered panel per candidate frontier -------------------------------------------------
def project(point_xz: Sequence[float], look: m.Look, w: int, h: int) -> tuple[float, float] | None:
    """The pixel (u, v) of the floor point (x, z) in a w x h picture of `look`; None behind the camera."""
    x, z, yaw, pitch = look.pose
    rel = np.array([point_xz[0] - x, -look.camera_y, point_xz[1] - z])
    cam = camera_rotation(yaw, pitch).T @ rel
    if cam[2] >= -1e-3:
        return None
    f, cx, cy = intrinsics(w, h, look.hfov_deg)
    return cx + f * cam[0] / -cam[2] - 0.5, cy - f * cam[1] / -cam[2] - 0.5


def look_towards(point_xz: Sequence[float], looks: Sequence[m.Look]) -> tuple[m.Look | None, float]:
    """The newest look whose field of view holds the point's direction (else the one nearest to it),
    and the point's bearing off that look's centre (rad, positive: to the left)."""
    best: tuple[tuple[bool, float], m.Look, float] | None = None
    for lk in looks:
        x, z, yaw, _ = lk.pose
        off = wrap(heading_to(point_xz[0] - x, point_xz[1] - z) - yaw)
        inside = abs(off) < math.radians(lk.hfov_deg) / 2
        key = (inside, lk.frame_id if inside else -abs(off))
        if best is None or key > best[0]:
            best = (key, lk, off)
    return (None, 0.0) if best is None else (best[1], best[2])


def frontier_panel(look_rgb: np.ndarray | None, look: m.Look | None, off: float, point_xz: Sequence[float],
                   number: int, h: int, w: int) -> np.ndarray:
    """One candidate's panel: the view towards it (black when the robot has none), a red line at the
    frontier's direction (its floor point's column), a red arrow from the bottom centre into that
direction, its number in red."""
    panel = np.zeros((h, w, 3), np.uint8) if look_rgb is None else cv2.resize(look_rgb, (w, h),
                                                                               interpolation=cv2.INTER_AREA)
    uv = project(point_xz, look, w, h) if look is not None else None
    if uv is not None and abs(off) < math.radians(look.hfov_deg) / 2:
        u, v = int(np.clip(round(uv[0]), 2, w - 3)), int(h * 0.4)  # the arrow points into that direction
    else:  # outside this view: the arrow points off its side
        u, v = (3, h // 2) if off > 0 else (w - 4, h // 2)
    cv2.line(panel, (u, 0), (u, h - 1), RED, 1)
    cv2.arrowedLine(panel, (w // 2, h - 2), (u, v), RED, 2, tipLength=0.25)
    scale = max(0.4, h / 120)
    (tw, th), _ = cv2.getTextSize(str(number), cv2.FONT_HERSHEY_SIMPLEX, scale, 2)
    tx = int(np.clip(u + 3, 0, w - tw - 1))
    cv2.putText(panel, str(number), (tx, th + 3), cv2.FONT_HERSHEY_SIMPLEX, scale, RED, 2)
    return panel


def choose_picture(points: Sequence[Sequence[float]], looks: Sequence[m.Look], looks_rgb: np.ndarray, max_h: int,
                   max_w: int) -> tuple[np.ndarray, m.VlmImage]:
    """The candidates' panels numbered 1..n, row-major in a grid of ceil(sqrt(n)) columns fitted to
    max_h x max_w (each panel keeps the looks' aspect)."""
    n = len(points)
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    lh, lw = looks_rgb.shape[1:3]
    s = min(max_w / cols / lw, max_h / rows / lh)
    ph, pw = max(8, int(lh * s)), max(8, int(lw * s))
    out = np.zeros((rows * ph, cols * pw, 3), np.uint8)
    for k, p in enumerate(points):
        look, off = look_towards(p, looks)
        rgb = looks_rgb[look.row] if look is not None else None
        r, c = divmod(k, cols)
        out[r * ph:(r + 1) * ph, c * pw:(c + 1) * pw] = frontier_panel(rgb, look, off, p, k + 1, ph, pw)
    return out, m.VlmImage(h=out.shape[0], w=out.shape[1], panels=n)
