"""A VLFM-style top-down obstacle map with navigable and explored layers, updated from depth frames.

Axis convention (same as stages.common.navgrid): rows grow with world +z, columns with world +x. Pixel
(r, c) covers world x in [ox + (c - c0) / ppm, ox + (c - c0 + 1) / ppm) and the like for z, where
(c0, r0) = (size // 2, size // 2) is the pixel whose corner sits at the map origin `origin_xz`
(world (0, 0) by default), ppm = px_per_m. The map is 1000 x 1000 px at 20 px/m (50 m x 50 m).

Per update (VLFM `ObstacleMap.update_map`):
- obstacles: every depth point (strictly inside the clip limits) whose height above the floor lies
  in [min_obstacle_height, max_obstacle_height] marks its cell. Obstacles only accumulate.
- navigable: not(obstacles dilated by a disk of the agent's radius).
- explored: the camera's horizontal FoV cone up to max depth, each ray stopping at the first
  obstacle cell, dilated 3x3, added to the explored layer; the layer is then cut to the navigable
  cells and to the connected region that holds the agent.

Depth holes: VLFM fills zero-depth holes with the maximum range before projecting. Here pixels at
the max-depth clip (no return) carry no surface: they add no obstacle, and their rays are free
space out to max depth. Pixels at the min-depth clip (something nearer than the sensor measures)
add no obstacle either, as their true position is unknown, and a column that saw nothing farther
reveals only out to min depth. Both follow from one rule for the cone's reach: the ray of an image column reveals out
to the farthest horizontal distance that any pixel of that column observed (clip pixels at their
clip depth), at most max depth. For a level camera in a room that is the full range up to the
walls (where the ray stops at the obstacle anyway), as in VLFM; for a camera pitched down at the
floor, or a surface right in front of it, it keeps the cone to what was actually seen. The cone's
angles are the horizontal FoV, whatever the pitch (as in VLFM).

Everything after the projection works on a crop around the agent and the new points, so an update
costs the same on a large map as on a small one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from stages.mapping.projection import back_project, intrinsics


@dataclass(frozen=True)
class MapConfig:
    size_px: int = 1000
    px_per_m: float = 20.0
    origin_xz: tuple[float, float] = (0.0, 0.0)  # world (x, z) of the map centre pixel's corner
    min_obstacle_height: float = 0.61  # metres above the floor
    max_obstacle_height: float = 0.88
    agent_radius: float = 0.18
    explored_dilate_px: int = 3  # kernel side for the new FoV cone (VLFM: 3x3)
    frontier_dilate_px: int = 5  # kernel side for the explored layer before frontier detection (VLFM: 5x5)
    min_unexplored_area_m2: float = 1.5  # smaller unexplored pockets count as explored

    @property
    def centre_px(self) -> int:
        return self.size_px // 2

    @property
    def radius_px(self) -> float:
        return self.agent_radius * self.px_per_m

    def world_to_px(self, x: Any, z: Any) -> tuple[Any, Any]:
        """(row, col) of the cell holding world (x, z); scalars give ints, arrays give int arrays."""
        r = np.floor((np.asarray(z, np.float64) - self.origin_xz[1]) * self.px_per_m).astype(np.int64) + self.centre_px
        c = np.floor((np.asarray(x, np.float64) - self.origin_xz[0]) * self.px_per_m).astype(np.int64) + self.centre_px
        if r.ndim == 0:
            return int(r), int(c)
        return r, c

    def px_to_world(self, r: Any, c: Any) -> tuple[Any, Any]:
        """World (x, z) of a cell's centre (fractional rows/cols are honoured)."""
        x = (np.asarray(c, np.float64) - self.centre_px + 0.5) / self.px_per_m + self.origin_xz[0]
        z = (np.asarray(r, np.float64) - self.centre_px + 0.5) / self.px_per_m + self.origin_xz[1]
        if x.ndim == 0:
            return float(x), float(z)
        return x, z


def navigable_kernel(radius_px: float) -> np.ndarray:
    """Disk of the agent's diameter, odd-sized (VLFM: int(2 r ppm), made odd; a square there)."""
    k = int(2 * radius_px)
    k += k % 2 == 0
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))


def compute_navigable(obstacles: np.ndarray, radius_px: float) -> np.ndarray:
    """not(obstacles dilated by the agent's disk) for a whole (or cropped) map."""
    return cv2.dilate(obstacles.view(np.uint8), navigable_kernel(radius_px)) == 0


def _pose_tuple(pose: Any) -> tuple[float, float, float, float]:
    if hasattr(pose, "x"):
        return float(pose.x), float(pose.z), float(pose.yaw), float(getattr(pose, "pitch", 0.0))
    vals = [float(v) for v in pose]
    return vals[0], vals[1], vals[2], (vals[3] if len(vals) > 3 else 0.0)


class ObstacleMap:
    """Obstacle, navigable and explored layers (bool, size x size); see the module docstring."""

    def __init__(self, cfg: MapConfig | None = None):
        self.cfg = cfg or MapConfig()
        n = self.cfg.size_px
        self._obstacles = np.zeros((n, n), bool)
        self._navigable = np.ones((n, n), bool)
        self._explored = np.zeros((n, n), bool)
        self._kernel = navigable_kernel(self.cfg.radius_px)
        self._k = self._kernel.shape[0] // 2
        self._bbox: tuple[int, int, int, int] | None = None  # r0, r1, c0, c1 (exclusive) of explored
        self.agent_px: tuple[int, int] = (self.cfg.centre_px, self.cfg.centre_px)
        self.agent_yaw = 0.0

    @property
    def obstacles(self) -> np.ndarray:
        return self._obstacles

    @property
    def navigable(self) -> np.ndarray:
        return self._navigable

    @property
    def explored(self) -> np.ndarray:
        return self._explored

    @property
    def explored_bbox(self) -> tuple[int, int, int, int] | None:
        """(r0, r1, c0, c1), end-exclusive, holding every explored cell; None before any update."""
        return self._bbox

    def world_to_px(self, x: Any, z: Any) -> tuple[Any, Any]:
        return self.cfg.world_to_px(x, z)

    def px_to_world(self, r: Any, c: Any) -> tuple[Any, Any]:
        return self.cfg.px_to_world(r, c)

    def reset(self) -> None:
        self._obstacles[:] = False
        self._navigable[:] = True
        self._explored[:] = False
        self._bbox = None

    def update(self, depth: np.ndarray, pose: Sequence[float] | Any, hfov_deg: float = 79.0,
               camera_height: float = 0.88, min_depth: float = 0.5, max_depth: float = 5.0,
               floor_y: float = 0.0) -> None:
        """Fold one depth frame taken at `pose` = (x, z, yaw, pitch) (or an object with those fields)."""
        cfg, n = self.cfg, self.cfg.size_px
        x, z, yaw, pitch = _pose_tuple(pose)
        cam_y = floor_y + camera_height
        pts = back_project(depth, hfov_deg, (x, cam_y, z), yaw, pitch, min_depth=min_depth, max_depth=max_depth)
        h = pts[:, 1] - floor_y
        pts = pts[(h >= cfg.min_obstacle_height) & (h <= cfg.max_obstacle_height)]
        ar, ac = cfg.world_to_px(x, z)
        if not (0 <= ar < n and 0 <= ac < n):
            raise ValueError(f"camera at ({x:.2f}, {z:.2f}) is off the map ({n} px at {cfg.px_per_m} px/m)")
        self.agent_px, self.agent_yaw = (ar, ac), yaw
        reach = max_depth * cfg.px_per_m
        rr, cc = cfg.world_to_px(pts[:, 0], pts[:, 2])
        inside = (rr >= 0) & (rr < n) & (cc >= 0) & (cc < n)
        rr, cc = rr[inside], cc[inside]
        self._obstacles[rr, cc] = True

        # The region whose layers can change: the cone's box and the new points, plus the kernel.
        m = math.ceil(reach) + 2
        r0, r1, c0, c1 = ar - m, ar + m + 1, ac - m, ac + m + 1
        if len(rr):
            r0, r1 = min(r0, int(rr.min())), max(r1, int(rr.max()) + 1)
            c0, c1 = min(c0, int(cc.min())), max(c1, int(cc.max()) + 1)
        k = self._k
        # Navigable is exact on [r0-k, r1+k) when computed from obstacles on [r0-2k, r1+2k).
        o_r0, o_r1, o_c0, o_c1 = max(r0 - 2 * k, 0), min(r1 + 2 * k, n), max(c0 - 2 * k, 0), min(c1 + 2 * k, n)
        nav = cv2.dilate(self._obstacles[o_r0:o_r1, o_c0:o_c1].view(np.uint8), self._kernel) == 0
        n_r0, n_r1, n_c0, n_c1 = max(r0 - k, 0), min(r1 + k, n), max(c0 - k, 0), min(c1 + k, n)
        nav = nav[n_r0 - o_r0:n_r1 - o_r0, n_c0 - o_c0:n_c1 - o_c0]
        self._navigable[n_r0:n_r1, n_c0:n_c1] = nav

        # FoV cone, cast on the obstacle crop around the agent (obstacles dilated 3x3 so that rays
        # cannot slip between the diagonal neighbours of a thin wall).
        s_r0, s_r1, s_c0, s_c1 = max(ar - m, 0), min(ar + m + 1, n), max(ac - m, 0), min(ac + m + 1, n)
        blockers = cv2.dilate(self._obstacles[s_r0:s_r1, s_c0:s_c1].view(np.uint8), np.ones((3, 3), np.uint8))
        limit = self._column_limits(depth, hfov_deg, pitch, max_depth) * cfg.px_per_m
        cone = self._cast_cone(blockers, (z - cfg.origin_xz[1]) * cfg.px_per_m + cfg.centre_px - s_r0,
                               (x - cfg.origin_xz[0]) * cfg.px_per_m + cfg.centre_px - s_c0,
                               yaw, hfov_deg, reach, limit, depth.shape[1])
        d = cfg.explored_dilate_px
        cone = cv2.dilate(cone, np.ones((d, d), np.uint8)).astype(bool)
        self._explored[s_r0:s_r1, s_c0:s_c1] |= cone
        self._explored[n_r0:n_r1, n_c0:n_c1] &= nav

        if self._bbox is None:
            self._bbox = (n_r0, n_r1, n_c0, n_c1)
        else:
            b = self._bbox
            self._bbox = (min(b[0], n_r0), max(b[1], n_r1), min(b[2], n_c0), max(b[3], n_c1))
        self._keep_agent_region()

    @staticmethod
    def _column_limits(depth: np.ndarray, hfov_deg: float, pitch: float, max_depth: float) -> np.ndarray:
        """Per image column, how far (m, horizontally) its ray may reveal: the farthest horizontal
        distance of any of its pixels' points (clip pixels at their clip depth), at most max depth."""
        hgt, w = depth.shape
        f, cx, cy = intrinsics(w, hgt, hfov_deg)
        u = (np.arange(w) + 0.5 - cx) / f
        v = (np.arange(hgt) + 0.5 - cy) / f
        # The camera-frame direction (u, -v, -1) pitched about x has horizontal part (u, -v sin p - cos p).
        along = -v * math.sin(pitch) - math.cos(pitch)
        scale = np.sqrt(u[None, :] ** 2 + along[:, None] ** 2)
        d = np.where(np.isfinite(depth), depth, max_depth)
        return np.minimum((d * scale).max(axis=0), max_depth)

    @staticmethod
    def _cast_cone(blockers: np.ndarray, ar: float, ac: float, yaw: float, hfov_deg: float, reach_px: float,
                   col_limit_px: np.ndarray, width: int) -> np.ndarray:
        """uint8 mask of the crop cells seen by rays fanned over the FoV from (ar, ac) (fractional px)."""
        half = math.radians(hfov_deg) / 2
        n_rays = max(2, math.ceil(2 * half * reach_px / 0.7) + 1)  # <= 0.7 px apart at full reach
        phi = np.linspace(-half, half, n_rays)  # to the right of the heading
        fx, fz = -math.sin(yaw), -math.cos(yaw)
        rx, rz = math.cos(yaw), -math.sin(yaw)
        dx = np.cos(phi) * fx + np.sin(phi) * rx
        dz = np.cos(phi) * fz + np.sin(phi) * rz
        f = (width / 2) / math.tan(half)
        col = np.clip((width / 2 + f * np.tan(phi)).astype(np.int64), 0, width - 1)
        s = np.arange(0.0, reach_px, 0.5)
        rows = np.floor(ar + dz[:, None] * s[None, :]).astype(np.int64)
        cols = np.floor(ac + dx[:, None] * s[None, :]).astype(np.int64)
        h, w = blockers.shape
        ok = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        rows_c, cols_c = np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)
        stop = (blockers[rows_c, cols_c] > 0) | ~ok
        visible = ~np.logical_or.accumulate(stop, axis=1) & (s[None, :] < col_limit_px[col][:, None])
        cone = np.zeros((h, w), np.uint8)
        cone[rows[visible], cols[visible]] = 1
        return cone

    def _keep_agent_region(self) -> None:
        """Cut explored to its connected region holding the agent (the nearest one if the agent's
        cell is not explored, e.g. when noise made it non-navigable)."""
        assert self._bbox is not None
        r0, r1, c0, c1 = self._bbox
        crop = self._explored[r0:r1, c0:c1]
        if not crop.any():
            self._bbox = None
            return
        count, labels = cv2.connectedComponents(crop.view(np.uint8), connectivity=8)
        if count > 2:
            ar, ac = self.agent_px[0] - r0, self.agent_px[1] - c0
            if 0 <= ar < crop.shape[0] and 0 <= ac < crop.shape[1] and labels[ar, ac] > 0:
                keep = labels[ar, ac]
            else:
                rs, cs = np.nonzero(labels)
                i = int(np.argmin((rs - ar) ** 2 + (cs - ac) ** 2))
                keep = labels[rs[i], cs[i]]
            crop &= labels == keep
        x, y, w, h = cv2.boundingRect(crop.view(np.uint8))
        self._bbox = (r0 + y, r0 + y + h, c0 + x, c0 + x + w)
