"""Paths on the mapper's map: fast marching (the shared NavGrid) on a crop around start and goal.

The map is 1000x1000 at 20 px/m; marching all of it costs ~100 ms, a crop of the part that matters
(start, goal and a margin) a few. Start and goal are snapped to the nearest navigable cell: the
robot may stand in the dilation of an obstacle it just saw, and an object's goal point is on its
surface, never navigable.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from stages.common.navgrid import NavGrid

Point = tuple[float, float]


@dataclass(frozen=True)
class MapFrame:
    """Where a map's pixels are: row = +z, column = +x, the centre pixel's corner at `origin_xz`."""

    size_px: int
    px_per_m: float
    origin_xz: tuple[float, float]

    def corner(self) -> Point:
        half = (self.size_px // 2) / self.px_per_m
        return self.origin_xz[0] - half, self.origin_xz[1] - half

    def px(self, p: Point) -> tuple[int, int]:
        x0, z0 = self.corner()
        return int(np.floor((p[1] - z0) * self.px_per_m)), int(np.floor((p[0] - x0) * self.px_per_m))


def crop_grid(navigable: np.ndarray, frame: MapFrame, points: list[Point], margin_m: float,
              clearance_m: float = 0.0) -> NavGrid:
    """The navigable map cut to the box around `points` plus `margin_m`, as a NavGrid, its free space
    shrunk by `clearance_m` (a path then keeps that much more room than the robot's radius)."""
    rows, cols = zip(*(frame.px(p) for p in points), strict=True)
    m = int(np.ceil(margin_m * frame.px_per_m))
    n = navigable.shape[0]
    r0, r1 = max(0, min(rows) - m), min(n, max(rows) + m + 1)
    c0, c1 = max(0, min(cols) - m), min(n, max(cols) + m + 1)
    x0, z0 = frame.corner()
    res = 1.0 / frame.px_per_m
    free = navigable[r0:r1, c0:c1]
    k = round(clearance_m * frame.px_per_m)
    if k > 0:
        free = cv2.erode(free.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1)),
                         borderValue=1).astype(bool)
    return NavGrid(free, origin=(x0 + c0 * res, z0 + r0 * res), resolution=res)


def snap(grid: NavGrid, p: Point, radius_m: float) -> Point | None:
    """`p` if navigable, else the centre of the nearest navigable cell within `radius_m`."""
    if grid.navigable(*p):
        return p
    r, c = grid.cell(*p)
    k = int(np.ceil(radius_m / grid.resolution))
    h, w = grid.free.shape
    rr, cc = np.mgrid[max(0, r - k):min(h, r + k + 1), max(0, c - k):min(w, c + k + 1)]
    if rr.size == 0:
        return None
    free = grid.free[rr, cc]
    if not free.any():
        return None
    d2 = (rr - r) ** 2 + (cc - c) ** 2
    d2 = np.where(free, d2, np.iinfo(d2.dtype).max)
    i = np.unravel_index(int(np.argmin(d2)), d2.shape)
    if d2[i] > k * k:
        return None
    return grid.centre(int(rr[i]), int(cc[i]))


def plan_path(navigable: np.ndarray, frame: MapFrame, start: Point, goal: Point,
              margins_m: tuple[float, ...] = (3.0, 8.0), start_snap_m: float = 1.0,
              goal_snap_m: float = 1.0, clearance_m: float = 0.05,
              taut_clearance_m: float = 0.1) -> tuple[list[Point] | None, str]:
    """A drivable polyline from `start` to (the navigable point nearest) `goal`, and why not if None:
    "start blocked" (the robot stands where the map has no free cell near it) or "unreachable".

    Tries the small crop first, then a wider one (a way round may leave the box); never the whole
    1000x1000 map, whose marching would stall the 30 Hz loop for a second.
    """
    for margin in margins_m:
        grid = crop_grid(navigable, frame, [start, goal], margin, clearance_m)
        s, g = snap(grid, start, start_snap_m), snap(grid, goal, goal_snap_m)
        if s is None:
            return None, "start blocked"
        if g is None:
            return None, "unreachable"
        field = grid.distance_field([g])
        if np.isfinite(grid.distance_at(field, *s)):
            path = grid.shortest_polyline(field, s, taut_clearance_m)  # corners cut with room to spare
            if path:
                return ([start, *path] if path[0] != start else path), "ok"
    return None, "unreachable"
