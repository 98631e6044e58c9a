"""Navigability computed from the geometry itself, so generated scenes and loaded meshes are alike.

On a 5 cm grid, a ray goes straight down from the top of the robot's height band (floor + robot
height). A cell is floor if the first thing it meets is the floor (within 5 cm): anything higher
in the band (a table top, a bed, a wall's top) makes it an obstacle. The free cells are then
eroded by the robot's radius (fast-marching distance to the nearest obstacle), so the robot is a
point on the result. Known limit: a tall object with no inner or bottom surfaces (a hollow
wardrobe open below) would look like floor from inside; walls here have no bottom face and the
floors stop at them, so a ray starting inside a wall meets nothing and is an obstacle.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
import skfmm

from stages.common.navgrid import RESOLUTION_M, NavGrid

FLOOR_TOLERANCE_M = 0.05


def free_space(vertices: np.ndarray, triangles: np.ndarray, floor_y: float, robot_height: float = 1.0,
               radius: float = 0.18, resolution: float = RESOLUTION_M,
               bounds: tuple[float, float, float, float] | None = None) -> NavGrid:
    """The NavGrid of a triangle mesh at the floor height `floor_y`."""
    if bounds is None:
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        bounds = (float(lo[0]), float(lo[2]), float(hi[0]), float(hi[2]))
    x0, z0, x1, z1 = bounds
    cols, rows = int(np.ceil((x1 - x0) / resolution)), int(np.ceil((z1 - z0) / resolution))
    xs = x0 + (np.arange(cols) + 0.5) * resolution
    zs = z0 + (np.arange(rows) + 0.5) * resolution
    gx, gz = np.meshgrid(xs, zs)
    top = floor_y + robot_height
    rays = np.stack([gx.ravel(), np.full(gx.size, top), gz.ravel(),
                     np.zeros(gx.size), -np.ones(gx.size), np.zeros(gx.size)], axis=1).astype(np.float32)
    rc = o3d.t.geometry.RaycastingScene()
    mesh = o3d.t.geometry.TriangleMesh()
    mesh.vertex.positions = o3d.core.Tensor(vertices.astype(np.float32))
    mesh.triangle.indices = o3d.core.Tensor(triangles.astype(np.int32))
    rc.add_triangles(mesh)
    t = rc.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    hit_y = top - t
    floor = np.isfinite(t) & (np.abs(hit_y - floor_y) <= FLOOR_TOLERANCE_M)
    floor = floor.reshape(rows, cols)
    return NavGrid(erode(floor, radius, resolution), origin=(x0, z0), resolution=resolution, floor_y=floor_y)


def erode(free: np.ndarray, radius: float, resolution: float) -> np.ndarray:
    """Cells at least `radius` from every non-free cell (the robot's centre may go there)."""
    if not free.any():
        return free
    padded = np.pad(free, 1, constant_values=False)  # beyond the grid is not free either
    phi = np.where(padded, 1.0, -1.0)
    dist = skfmm.distance(phi, dx=resolution)[1:-1, 1:-1]  # from each cell centre to the blocked cells' edge
    return free & (dist >= radius)
