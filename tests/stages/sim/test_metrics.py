"""Metric functions against hand-computed cases: straight line, blocked door, turn-only start."""

from __future__ import annotations

import math

import pytest

from stages.sim.metrics import aggregate, score_episode, sct, simplify, spl, t_star_reference, t_star_turn_aware
from tests.stages.sim.grids import open_room, wall_with_door

V, W = 0.25, math.radians(30)


def test_spl_and_sct_definitions() -> None:
    assert spl(True, 4.0, 5.0) == pytest.approx(0.8)
    assert spl(True, 4.0, 3.9) == 1.0
    assert spl(False, 4.0, 4.0) == 0.0
    assert sct(True, 20.0, 16.0) == pytest.approx(0.8)
    assert sct(True, 10.0, 16.0) == 1.0
    assert t_star_reference(4.0) == 16.0


def test_straight_line_t_star() -> None:
    g = open_room()
    path = g.path(g.distance_field([(2.0, 0.5)]), (2.0, 3.5))  # 3 m straight along -z
    assert len(simplify(path, 0.05)) == 2
    assert t_star_turn_aware(path, 0.0, V, W) == pytest.approx(3.0 / V, rel=0.02)
    assert t_star_turn_aware(path, math.pi, V, W) == pytest.approx(3.0 / V + 6.0, rel=0.02)  # 180 deg first


def test_blocked_door_t_star_includes_the_corner() -> None:
    g = wall_with_door(door_x=3.0)  # wall z in [1.90, 2.05), door x in [2.70, 3.30)
    start, goal = (1.0, 3.0), (1.0, 1.0)
    path = g.shortest_polyline(g.distance_field([goal]), start)
    assert len(path) <= 6  # taut: start, around the door's two near corners, goal (plus cell wiggles)
    t = t_star_turn_aware(path, 0.0, V, W)
    # Facing -z, head for the corner (2.7, 2.05): a right turn of a1; there turn to -z (a1 again),
    # through the 0.15 m wall, then turn a3 toward the goal.
    a1, a3 = math.atan2(1.7, 0.95), math.atan2(1.7, 0.9)
    length = math.hypot(1.7, 0.95) + 0.15 + math.hypot(1.7, 0.9)
    assert t == pytest.approx(length / V + (2 * a1 + a3) / W, rel=0.05)
    assert t > length / V + 5.0  # the turns cost seconds


def test_turn_only_start() -> None:
    # Goal 0.3 m behind the agent: t* is half a turn plus the short drive; reference t* ignores the turn.
    path = [(2.0, 2.0), (2.0, 2.3)]
    assert t_star_turn_aware(path, 0.0, V, W) == pytest.approx(math.pi / W + 0.3 / V)
    m = score_episode(episode_id="e", scene_id="s", object_category="tv", called_stop=True, dtg_m=0.05,
                      success_distance=0.1, d0=0.3, path_m=0.35, completion_s=8.0, collisions=0,
                      t_star_turn_aware_s=t_star_turn_aware(path, 0.0, V, W))
    assert m.success and m.spl == pytest.approx(0.3 / 0.35)
    assert m.sct == pytest.approx(1.2 / 8.0) and m.sct_turn_aware == pytest.approx(7.2 / 8.0)
    failed = score_episode(episode_id="f", scene_id="s", object_category="tv", called_stop=True, dtg_m=0.5,
                           success_distance=0.1, d0=3, path_m=3, completion_s=12, collisions=2, t_star_turn_aware_s=12)
    agg = aggregate([m, failed])
    assert agg["success_rate"] == 0.5 and agg["spl"] == pytest.approx(m.spl / 2)
