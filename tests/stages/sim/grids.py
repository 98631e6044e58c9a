"""Hand-made navigability grids for the simulator tests."""

from __future__ import annotations

import numpy as np

from stages.common.navgrid import NavGrid


def open_room(width_m: float = 4.0, depth_m: float = 4.0) -> NavGrid:
    """A free rectangle from (0, 0) to (width, depth) in world x, z, with a one-cell wall around it."""
    res = 0.05
    rows, cols = round(depth_m / res) + 2, round(width_m / res) + 2
    free = np.zeros((rows, cols), bool)
    free[1:-1, 1:-1] = True
    return NavGrid(free, origin=(-res, -res), resolution=res)


def wall_with_door(door_x: float = 3.0) -> NavGrid:
    """A 4 x 4 m room split at z = 2 by a wall with a 0.6 m door centred at x = door_x."""
    g = open_room()
    r = g.cell(0.0, 2.0)[0]
    g.free[r - 1 : r + 2, :] = False
    c0, c1 = g.cell(door_x - 0.3, 2.0)[1], g.cell(door_x + 0.3, 2.0)[1]
    g.free[r - 1 : r + 2, c0:c1] = True
    return g
