"""Frontiers of the explored area, after VLFM's `detect_frontier_waypoints`.

1. The explored layer is dilated 5x5 and cut to the navigable cells.
2. Unexplored pockets: connected regions of navigable, unexplored cells smaller than 1.5 m^2 that
   are enclosed (do not reach out of the explored area's neighbourhood) count as explored.
3. The contours of the result (cv2.findContours, every contour pixel) are split where they do not
   touch unexplored navigable space: a contour point is a frontier point only if one of its 8
   neighbours is navigable and unexplored, and it is not on the map's edge. So the contour beside
   an obstacle (its inflated, non-navigable zone) or along the map's edge is not frontier.
4. Each run of more than 2 consecutive frontier points is a frontier; its waypoint is the contour
   point at half its arc length (VLFM interpolates; this is the nearer of the two pixels, so the
   waypoint is always an explored, navigable cell).

Deviation: VLFM takes only external contours, because its explored layer has its holes filled;
here (holes are kept in the explored layer) the contours of holes count too (`include_holes`),
so a large unexplored region enclosed by explored space still yields a frontier.

Everything runs on the crop of the explored area's bounding box plus a margin, so the cost follows
the explored area, not the map size.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from stages.mapping.obstacle_map import MapConfig, navigable_kernel

MARGIN_PX = 20  # crop margin around the explored area; unexplored regions reaching it are not pockets


@dataclass
class Frontier:
    points: np.ndarray  # (K, 2) int, map (row, col) along the contour
    waypoint_px: tuple[int, int]  # (row, col)
    waypoint_xz: tuple[float, float] | None = None  # world (x, z) of the waypoint cell's centre

    @property
    def length_px(self) -> float:
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())


def _bbox(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    x, y, w, h = cv2.boundingRect(mask.view(np.uint8))
    if w == 0 or h == 0:
        return None
    return y, y + h, x, x + w


def _runs(good: np.ndarray) -> list[np.ndarray]:
    """Index arrays of the maximal runs of True in a circular boolean sequence."""
    n = len(good)
    if good.all():
        return [np.arange(n)]
    start = int(np.flatnonzero(~good)[0]) + 1  # begin just after a non-frontier point: no run wraps
    order = (np.arange(n) + start) % n
    g = np.concatenate([[False], good[order], [False]]).astype(np.int8)
    edges = np.diff(g)
    begins, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [order[b:e] for b, e in zip(begins, ends, strict=True)]


def _midpoint(points: np.ndarray) -> int:
    """Index of the point at half the polyline's arc length (the nearer of the two around it)."""
    if len(points) < 2:
        return 0
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points.astype(np.float64), axis=0), axis=1))])
    half = cum[-1] / 2
    i = int(np.searchsorted(cum, half))
    if i > 0 and half - cum[i - 1] <= cum[i] - half:
        i -= 1
    return i


def extract_frontiers(explored: np.ndarray, obstacles: np.ndarray, cfg: MapConfig | float = 20.0, *,
                      navigable: np.ndarray | None = None, bbox: tuple[int, int, int, int] | None = None,
                      include_holes: bool = True) -> list[Frontier]:
    """Frontiers of a map's explored layer (bool HxW) given its obstacles (bool HxW).

    `cfg` is the map's MapConfig, or just its px/m (then the map centre is world (0, 0) and the
    VLFM defaults apply). `navigable`, when given, saves recomputing it from `obstacles`; `bbox`
    (r0, r1, c0, c1) may bound the explored cells (ObstacleMap.explored_bbox) to skip finding it.
    """
    if not isinstance(cfg, MapConfig):
        cfg = MapConfig(size_px=explored.shape[0], px_per_m=float(cfg))
    explored = np.ascontiguousarray(explored, dtype=bool)
    h, w = explored.shape
    box = bbox if bbox is not None else _bbox(explored)
    if box is None:
        return []
    d = cfg.frontier_dilate_px
    r0, r1 = max(box[0] - MARGIN_PX, 0), min(box[1] + MARGIN_PX, h)
    c0, c1 = max(box[2] - MARGIN_PX, 0), min(box[3] + MARGIN_PX, w)
    if navigable is not None:
        nav = navigable[r0:r1, c0:c1]
    else:  # navigable is exact inside the crop when computed from the obstacles a kernel beyond it
        kernel = navigable_kernel(cfg.radius_px)
        k = kernel.shape[0] // 2
        o_r0, o_r1, o_c0, o_c1 = max(r0 - k, 0), min(r1 + k, h), max(c0 - k, 0), min(c1 + k, w)
        obst = np.ascontiguousarray(obstacles[o_r0:o_r1, o_c0:o_c1], dtype=bool)
        nav = cv2.dilate(obst.view(np.uint8), kernel) == 0
        nav = nav[r0 - o_r0:r1 - o_r0, c0 - o_c0:c1 - o_c0]
    nav = np.ascontiguousarray(nav)
    expl = cv2.dilate(explored[r0:r1, c0:c1].view(np.uint8), np.ones((d, d), np.uint8)).astype(bool) & nav

    unexplored = nav & ~expl
    # Pockets: unexplored components that neither reach the crop's border (the outside world)
    # nor reach the map's edge, smaller than the area threshold.
    count, labels, stats, _ = cv2.connectedComponentsWithStats(unexplored.view(np.uint8), connectivity=8)
    if count > 1:
        x, y, bw, bh, area = (stats[1:, i] for i in range(5))
        hh, ww = unexplored.shape
        enclosed = (x > 0) & (y > 0) & (x + bw < ww) & (y + bh < hh)
        small = enclosed & (area < cfg.min_unexplored_area_m2 * cfg.px_per_m ** 2)
        if small.any():
            fill = np.concatenate([[False], small])[labels]  # lookup table over the labels
            expl |= fill
            unexplored &= ~fill

    near_unexplored = cv2.dilate(unexplored.view(np.uint8), np.ones((3, 3), np.uint8)) > 0
    mode = cv2.RETR_LIST if include_holes else cv2.RETR_EXTERNAL
    contours, _ = cv2.findContours(expl.view(np.uint8), mode, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return []
    # Frontier test for every contour point at once; then only the contours with frontier points
    # are split (a map with many obstacle islands has many contours and few frontiers).
    lengths = np.array([len(c) for c in contours])
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    xy = np.concatenate(contours)[:, 0, :]
    mr, mc = xy[:, 1] + r0, xy[:, 0] + c0
    good = near_unexplored[xy[:, 1], xy[:, 0]] & (mr > 0) & (mr < h - 1) & (mc > 0) & (mc < w - 1)
    out: list[Frontier] = []
    for i in np.flatnonzero(np.logical_or.reduceat(good, starts)):
        sl = slice(starts[i], starts[i] + lengths[i])
        pts = np.stack([mr[sl], mc[sl]], axis=1)
        for run in _runs(good[sl]):
            if len(run) <= 2:
                continue
            piece = pts[run]
            wr, wc = (int(v) for v in piece[_midpoint(piece)])
            out.append(Frontier(piece, (wr, wc), cfg.px_to_world(wr, wc)))
    return out
