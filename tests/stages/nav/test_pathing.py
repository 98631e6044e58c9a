"""Paths on a hand-drawn map: through the door, none through walls, snapped starts and goals."""

from __future__ import annotations

import itertools

import numpy as np

from stages.nav.pathing import MapFrame, plan_path

FRAME = MapFrame(200, 20.0, (0.0, 0.0))  # 10 x 10 m, the centre pixel's corner at the world origin


def room_with_wall(door: bool = True) -> np.ndarray:
    """Free everywhere but a wall along z = 0 (rows 98-101), with a 1 m door at x in [2, 3] if asked."""
    nav = np.ones((200, 200), bool)
    nav[98:102, :] = False
    if door:
        nav[98:102, 140:160] = True
    return nav


def test_the_path_goes_through_the_door() -> None:
    path, why = plan_path(room_with_wall(), FRAME, (-3.0, -2.0), (-3.0, 2.0))
    assert why == "ok" and path[0] == (-3.0, -2.0) and np.hypot(path[-1][0] + 3.0, path[-1][1] - 2.0) < 0.1
    crossings = [a[0] + (b[0] - a[0]) * (0 - a[1]) / (b[1] - a[1])
                 for a, b in itertools.pairwise(path) if (a[1] < 0) != (b[1] < 0)]
    assert len(crossings) == 1 and 2.0 <= crossings[0] <= 3.0, path  # it crossed the wall in the door
    assert sum(np.hypot(b[0] - a[0], b[1] - a[1]) for a, b in itertools.pairwise(path)) > 8.0


def test_no_door_is_unreachable_and_a_blocked_start_is_said_so() -> None:
    assert plan_path(room_with_wall(door=False), FRAME, (-3.0, -2.0), (-3.0, 2.0)) == (None, "unreachable")
    nav = np.zeros((200, 200), bool)
    nav[150:, :] = True
    assert plan_path(nav, FRAME, (0.0, -3.0), (0.0, 3.0)) == (None, "start blocked")


def test_a_goal_inside_an_obstacle_is_snapped_to_the_nearest_free_cell() -> None:
    nav = room_with_wall()
    nav[40:50, 40:50] = False  # a table around (-3.0, -2.8)
    path, why = plan_path(nav, FRAME, (-3.0, -1.0), (-2.75, -2.75))
    assert why == "ok" and 0.0 < np.hypot(path[-1][0] + 2.75, path[-1][1] + 2.75) <= 1.0
