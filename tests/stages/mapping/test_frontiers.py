"""Frontiers on hand-drawn maps: where explored space meets unexplored navigable space."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stages.mapping.frontiers import Frontier, extract_frontiers
from stages.mapping.obstacle_map import MapConfig, ObstacleMap, compute_navigable

N = 400
CFG = MapConfig(size_px=N)
# A 4 m x 4 m room (80 px) with 1 px walls, rows/cols 160..240.
R0, R1, C0, C1 = 160, 240, 160, 240


def room(opening: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(explored, obstacles): a walled room, fully explored inside; `opening` = the (c_from, c_to)
    columns of a gap in its top wall, explored up to the wall's line."""
    obstacles = np.zeros((N, N), bool)
    obstacles[R0, C0:C1 + 1] = obstacles[R1, C0:C1 + 1] = True
    obstacles[R0:R1 + 1, C0] = obstacles[R0:R1 + 1, C1] = True
    if opening is not None:
        obstacles[R0, opening[0]:opening[1]] = False
    nav = compute_navigable(obstacles, CFG.radius_px)
    explored = np.zeros((N, N), bool)
    explored[R0 + 1:R1, C0 + 1:C1] = True
    if opening is not None:
        explored[R0, opening[0]:opening[1]] = True
    return explored & nav, obstacles


def test_room_with_one_opening_has_one_frontier_in_the_opening() -> None:
    explored, obstacles = room(opening=(190, 210))
    frontiers = extract_frontiers(explored, obstacles, CFG)
    assert len(frontiers) == 1
    f = frontiers[0]
    assert isinstance(f, Frontier)
    rows, cols = f.points[:, 0], f.points[:, 1]
    assert rows.max() <= R0 and rows.min() >= R0 - 4  # on the outer side of the doorway
    assert cols.min() >= 190 - 4 and cols.max() <= 210 + 4
    assert f.waypoint_px[1] == pytest.approx(199.5, abs=1.0)  # the middle of the gap
    assert R0 - 4 <= f.waypoint_px[0] <= R0
    assert f.waypoint_xz == pytest.approx(CFG.px_to_world(*f.waypoint_px))
    assert f.length_px > 10


def test_closed_room_has_no_frontier() -> None:
    explored, obstacles = room()
    assert extract_frontiers(explored, obstacles, CFG) == []
    assert extract_frontiers(explored, obstacles, 20.0) == []  # px/m alone


def test_small_unexplored_pocket_is_no_frontier_but_a_large_one_is() -> None:
    explored, obstacles = room()
    small = explored.copy()
    small[190:210, 190:210] = False  # 1 m x 1 m unseen patch
    assert extract_frontiers(small, obstacles, CFG) == []
    large = explored.copy()
    large[180:220, 180:220] = False  # 2 m x 2 m: a hole in the explored area with unexplored space in it
    frontiers = extract_frontiers(large, obstacles, CFG)
    assert len(frontiers) == 1
    wr, wc = frontiers[0].waypoint_px
    assert 176 <= wr <= 224 and 176 <= wc <= 224


def test_pocket_behind_furniture_is_filled() -> None:
    explored, obstacles = room()
    obstacles[195:205, 195:205] = True  # a table
    explored &= compute_navigable(obstacles, CFG.radius_px)
    explored[205:215, 190:210] = False  # its unseen far side, under 1.5 m^2
    assert extract_frontiers(explored, obstacles, CFG) == []


def test_open_disc_is_one_closed_frontier_with_its_waypoint_on_it() -> None:
    explored = np.zeros((N, N), bool)
    yy, xx = np.mgrid[:N, :N]
    explored[(yy - 200) ** 2 + (xx - 200) ** 2 <= 30 ** 2] = True
    frontiers = extract_frontiers(explored, np.zeros((N, N), bool), CFG)
    assert len(frontiers) == 1
    f = frontiers[0]
    assert f.length_px == pytest.approx(2 * math.pi * 32, rel=0.1)
    assert math.hypot(f.waypoint_px[0] - 200, f.waypoint_px[1] - 200) == pytest.approx(32, abs=1.5)


def test_map_edge_is_no_frontier() -> None:
    explored = np.zeros((N, N), bool)
    explored[:, :50] = True  # explored up to the left edge, open to the right
    frontiers = extract_frontiers(explored, np.zeros((N, N), bool), CFG)
    assert len(frontiers) == 1
    assert (frontiers[0].points[:, 1] >= 50).all()  # only the right side, not the edges
    assert frontiers[0].waypoint_px == (pytest.approx(N / 2, abs=2), pytest.approx(51, abs=1))


def test_two_openings_give_two_frontiers() -> None:
    explored, obstacles = room(opening=(170, 185))
    obstacles[R1, 215:230] = False
    explored[R1, 215:230] = True
    explored &= compute_navigable(obstacles, CFG.radius_px)
    frontiers = sorted(extract_frontiers(explored, obstacles, CFG), key=lambda f: f.waypoint_px[0])
    assert len(frontiers) == 2
    assert frontiers[0].waypoint_px[1] == pytest.approx(177, abs=1.5)
    assert frontiers[1].waypoint_px[1] == pytest.approx(222, abs=1.5)
    assert frontiers[1].waypoint_px[0] >= R1


def test_map_layers_give_the_same_frontiers() -> None:
    m = ObstacleMap(CFG)
    explored, obstacles = room(opening=(190, 210))
    m.obstacles[:] = obstacles
    m.navigable[:] = compute_navigable(obstacles, CFG.radius_px)
    m.explored[:] = explored
    a = extract_frontiers(m.explored, m.obstacles, m.cfg)
    b = extract_frontiers(m.explored, m.obstacles, m.cfg, navigable=m.navigable, bbox=(R0, R1, C0, C1))
    assert [f.waypoint_px for f in a] == [f.waypoint_px for f in b]
