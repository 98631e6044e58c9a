"""Geodesic distances on the navigability grid, against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np

from tests.stages.sim.grids import open_room, wall_with_door


def test_straight_line_distance() -> None:
    g = open_room()
    assert abs(g.geodesic((0.5, 0.5), [(3.5, 0.5)]) - 3.0) < 0.06
    diag = g.geodesic((0.5, 0.5), [(3.5, 3.5)])
    assert abs(diag - 3 * math.sqrt(2)) < 0.1


def test_blocked_door_goes_around() -> None:
    g = wall_with_door(door_x=3.0)
    start, goal = (1.0, 1.0), (1.0, 3.0)
    d = g.geodesic(start, [goal])
    via_door = 2 * math.hypot(3.0 - 0.3 - 1.0, 2.0 - 1.0)  # past the near edge of the 0.6 m door and back
    assert abs(d - via_door) < 0.15, d
    assert d > 2.0 + 1.0  # much longer than the straight 2 m through the wall


def test_unreachable_is_inf_and_path_descends() -> None:
    g = wall_with_door()
    g.free[:, :] = g.free & (np.arange(g.free.shape[0])[:, None] < g.cell(0, 1.9)[0])  # close the door
    assert math.isinf(g.geodesic((1.0, 1.0), [(1.0, 3.0)]))
    g = open_room()
    field = g.distance_field([(3.5, 0.5)])
    path = g.path(field, (0.5, 0.5))
    assert path[0] == (0.5, 0.5)
    assert math.hypot(path[-1][0] - 3.5, path[-1][1] - 0.5) < 0.05
