"""Geodesic distances and taut paths on the navigability grid, against hand-computed cases."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from stages.common.navgrid import NavGrid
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


def serpentine(n: int = 400, resolution: float = 0.05) -> NavGrid:
    """A square of corridors, each wall open at alternate ends: a long winding path."""
    free = np.ones((n, n), bool)
    for k, r in enumerate(range(40, n - 20, 40)):
        free[r:r + 4, :] = False
        free[r:r + 4, :30] = bool(k % 2)
        free[r:r + 4, -30:] = not k % 2
    return NavGrid(free, origin=(0.0, 0.0), resolution=resolution)


def test_a_winding_path_is_pulled_taut_with_few_sight_checks(monkeypatch: pytest.MonkeyPatch) -> None:
    g = serpentine()
    goal, start = (1.0, 1.0), (19.0, 19.0)
    field = g.distance_field([goal])
    calls = []
    sight = g.line_of_sight
    monkeypatch.setattr(g, "line_of_sight", lambda a, b, c=0.02: calls.append(1) or sight(a, b, c))
    poly = g.shortest_polyline(field, start)
    cells = g.path(field, start)
    assert len(cells) > 3000 and poly[0] == start and poly[-1] == cells[-1]
    assert 9 * 2 <= len(poly) - 1 <= 40, len(poly)  # 9 walls: about two corners each, not a staircase
    assert all(sight(a, b, 0.02) for a, b in itertools.pairwise(poly))
    # the old farthest-first scan made O(n) checks per corner (millions here): log n per corner now
    assert len(calls) < 30 * len(poly), len(calls)
