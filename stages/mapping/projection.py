"""Back-projection of a depth image (and optional mask) into world points.

The inverse of stages.sim.render's pinhole camera: x right, y up, -z forward in the camera frame,
rotated by pitch about x, then by yaw about +y, at the camera's height above the floor. Depth is
along the optical axis, so a pixel's point is depth * (u / f, -v / f, -1) in the camera frame.
"""

from __future__ import annotations

import math

import numpy as np

from stages.common.camera import intrinsics


def camera_rotation(yaw: float, pitch: float) -> np.ndarray:
    cp, sp, cy, sy = math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    pitch_m = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    yaw_m = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    return yaw_m @ pitch_m


def back_project(depth: np.ndarray, hfov_deg: float, position: tuple[float, float, float], yaw: float,
                 pitch: float, mask: np.ndarray | None = None, min_depth: float = 0.0,
                 max_depth: float = math.inf) -> np.ndarray:
    """World points (N, 3) of the pixels with depth strictly inside (min_depth, max_depth) (and in `mask`).

    `position` is the camera's world position (x, y, z). Pixels at the clip limits carry no
    surface (nothing was there, or it was too near) and are left out.
    """
    h, w = depth.shape
    f, cx, cy = intrinsics(w, h, hfov_deg)
    keep = (depth > min_depth) & (depth < max_depth) & np.isfinite(depth)
    if mask is not None:
        keep &= mask
    rows, cols = np.nonzero(keep)
    d = depth[rows, cols].astype(np.float64)
    cam = np.stack([(cols + 0.5 - cx) / f * d, -(rows + 0.5 - cy) / f * d, -d], axis=1)
    return cam @ camera_rotation(yaw, pitch).T + np.asarray(position, np.float64)
