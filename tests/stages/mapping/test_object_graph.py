"""The object graph: merging, views, votes, blacklist, near/far/edge rules and goal points."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stages.mapping.object_graph import GraphConfig, ObjectGraph


def blob(centre: tuple[float, float, float], size: float = 0.4, n: int = 800, seed: int = 0) -> np.ndarray:
    """Points filling a cube of side `size` around `centre`."""
    rng = np.random.default_rng(seed)
    return np.asarray(centre) + rng.uniform(-size / 2, size / 2, (n, 3))


CHAIR = (3.0, 0.5, 0.0)
POSE = (0.0, 0.0, -math.pi / 2, 0.0)  # at the origin facing +x (yaw -pi/2)


def moved(i: int) -> tuple[float, float, float, float]:
    """Poses 0.5 m apart on a line, facing the chair."""
    return (0.0, -0.5 * i, -math.pi / 2, 0.0)


def test_overlapping_detections_merge_and_distant_ones_do_not() -> None:
    g = ObjectGraph()
    a = g.add_detection("chair", 0.8, blob(CHAIR), 1, POSE)
    b = g.add_detection("chair", 0.7, blob((3.1, 0.5, 0.05), seed=1), 2, POSE)
    c = g.add_detection("chair", 0.9, blob((3.0, 0.5, 2.0), seed=2), 3, POSE)
    assert a is not None and a == b and c not in (None, a)
    assert len(g) == 2
    obj = g.get(a)
    assert obj is not None and obj.n_detections == 2
    assert obj.centroid == pytest.approx((3.05, 0.5, 0.025), abs=0.03)


def test_same_label_within_merge_distance_merges_without_overlap() -> None:
    g = ObjectGraph()
    a = g.add_detection("tv", 0.8, blob((3.0, 1.0, 0.0), size=0.2), 1, POSE)
    b = g.add_detection("tv", 0.8, blob((3.0, 1.0, 0.35), size=0.2, seed=1), 2, POSE)  # no shared voxel
    c = g.add_detection("tv", 0.8, blob((3.0, 1.0, 1.2), size=0.2, seed=2), 3, POSE)
    assert a == b and c != a


def test_other_label_merges_only_on_strong_overlap() -> None:
    g = ObjectGraph()
    a = g.add_detection("chair", 0.9, blob(CHAIR), 1, POSE)
    b = g.add_detection("couch", 0.5, blob(CHAIR, seed=1), 2, POSE)  # same place: strong overlap
    c = g.add_detection("couch", 0.9, blob((3.0, 0.5, 0.35), seed=2), 3, POSE)  # touches only
    assert a == b and c != a


def test_votes_pick_the_label_with_the_largest_summed_score() -> None:
    g = ObjectGraph()
    oid = g.add_detection("chair", 0.9, blob(CHAIR), 1, moved(0))
    g.add_detection("couch", 0.5, blob(CHAIR, seed=1), 2, moved(1))
    obj = g.get(oid)
    assert obj is not None and obj.label == "chair" and obj.score == pytest.approx(0.9)
    g.add_detection("couch", 0.6, blob(CHAIR, seed=2), 3, moved(2))  # couch 1.1 > chair 0.9
    assert obj.label == "couch" and obj.score == pytest.approx(0.6)
    assert obj.votes == pytest.approx({"chair": 0.9, "couch": 1.1})


def test_confirmed_after_three_distinct_views() -> None:
    g = ObjectGraph()
    oid = None
    for frame in range(5):  # the same pose: one view however many frames
        oid = g.add_detection("bed", 0.8, blob(CHAIR, seed=frame), frame, POSE)
    obj = g.get(oid)
    assert obj is not None and obj.n_views == 1 and not obj.confirmed
    for _ in range(3):  # an old frame id, even from elsewhere: no new view
        g.add_detection("bed", 0.8, blob(CHAIR), 0, moved(2))
    assert obj.n_views == 1
    # the paper's reference: distinct after more than 0.1 m or 0.05 rad (2.9 deg)
    g.add_detection("bed", 0.8, blob(CHAIR), 10, (0.08, 0.0, -math.pi / 2, 0.0))  # 0.08 m: same view
    g.add_detection("bed", 0.8, blob(CHAIR), 11, (0.0, 0.0, -math.pi / 2 + math.radians(2.5), 0.0))  # 2.5 deg
    assert obj.n_views == 1 and g.confirmed() == []
    g.add_detection("bed", 0.8, blob(CHAIR), 12, moved(1))
    g.add_detection("bed", 0.8, blob(CHAIR, seed=9), 12, moved(1))  # two masks of it in one frame
    assert obj.n_views == 2 and not obj.confirmed
    g.add_detection("bed", 0.8, blob(CHAIR), 13, (0.0, 0.0, -math.pi / 2 + math.radians(3.5), 0.0))  # turned
    assert obj.n_views == 3 and obj.confirmed
    assert [o.id for o in g.confirmed()] == [oid]
    assert [o.id for o in g.confirmed("bed")] == [oid] and g.confirmed("chair") == []


def test_blacklist_needs_three_confident_rejections() -> None:
    g = ObjectGraph()
    oid = None
    for i in range(3):
        oid = g.add_detection("toilet", 0.8, blob(CHAIR, seed=i), i, moved(i))
    assert oid is not None and [o.id for o in g.confirmed()] == [oid]
    assert not g.reject(oid, 0.9)
    assert not g.reject(oid, 0.7)
    for _ in range(4):
        assert not g.reject(oid, 0.3)  # unsure verdicts do not count
    assert g.blacklisted == frozenset() and g.goal_point(oid, (0.0, 0.0)) is not None
    assert g.reject(oid, 0.6)
    assert g.blacklisted == frozenset({oid})
    assert g.confirmed() == [] and g.goal_point(oid, (0.0, 0.0)) is None
    # New sightings join the blacklisted object (no twin appears) and do not revive it.
    for i in range(3, 6):
        assert g.add_detection("toilet", 0.95, blob(CHAIR, seed=i), i, moved(i)) == oid
    assert len(g) == 1 and g.confirmed() == [] and g.get(oid).blacklisted
    assert not g.reject(12345, 1.0)


def test_too_near_detections_are_dropped() -> None:
    g = ObjectGraph()
    assert g.add_detection("chair", 0.9, blob((0.8, 0.88, 0.0), size=0.2), 1, POSE) is None
    assert g.add_detection("chair", 0.9, np.empty((0, 3)), 1, POSE) is None
    assert len(g) == 0


def test_far_and_edge_detections_stay_provisional() -> None:
    g = ObjectGraph(GraphConfig(max_depth=5.0))
    far = g.add_detection("sink", 0.9, blob((4.9, 0.88, 0.0), size=0.2), 1, POSE)
    obj = g.get(far)
    assert obj is not None and obj.provisional and obj.n_views == 0
    edge = g.add_detection("plant", 0.9, blob((3.0, 0.5, 2.0)), 1, POSE, provisional=True)
    for i in range(1, 4):
        g.add_detection("plant", 0.9, blob((3.0, 0.5, 2.0), seed=i), i + 1, moved(i), provisional=True)
    plant = g.get(edge)
    assert plant is not None and plant.provisional and plant.n_views == 0 and not plant.confirmed
    assert g.add_detection("sink", 0.9, blob((4.55, 0.88, 0.0), size=0.2, seed=5), 2, POSE) == far  # nearer: firm
    assert not obj.provisional and obj.n_views == 1


def test_goal_is_the_closest_point_of_the_largest_cluster() -> None:
    g = ObjectGraph()
    big = blob((3.0, 0.5, 0.0), size=0.4, n=3000)
    small = blob((2.0, 0.5, 0.6), size=0.15, n=150, seed=1)  # nearer the agent, but a minor cluster
    oid = g.add_detection("couch", 0.9, np.concatenate([big, small]), 1, POSE)
    assert oid is not None and len(g) == 1
    gx, gz = g.goal_point(oid, (0.0, 0.0))
    assert gx == pytest.approx(2.8, abs=0.06)  # the big blob's near face (x = 3 - 0.2)
    assert abs(gz) < 0.25
    gx, gz = g.goal_point(oid, (6.0, 0.0))  # from the other side: its far face
    assert gx == pytest.approx(3.2, abs=0.06)


def test_goal_ignores_provisional_points_when_firm_ones_exist() -> None:
    g = ObjectGraph()
    oid = g.add_detection("bed", 0.9, blob((3.0, 0.5, 0.0), n=2000), 1, POSE)
    g.add_detection("bed", 0.9, blob((2.7, 0.5, 0.0), n=2000, seed=1), 2, moved(3), provisional=True)
    gx, _ = g.goal_point(oid, (0.0, 0.0))
    assert gx == pytest.approx(2.8, abs=0.06)  # not the provisional points' 2.5


def test_goal_is_on_the_points_of_the_objects_own_label() -> None:
    """A plant beside a bed whose boxes' masks bled onto the bed merges into it (strong overlap);
    the bed's goal stays on the bed (2-1 at da87e61 stopped at the plant, 1.1 m from the bed)."""
    g = ObjectGraph()
    bed = blob((3.0, 0.5, 0.0), size=0.6, n=4000)
    oid = g.add_detection("bed", 0.9, bed, 1, POSE)
    # the plant's detection: its own points (nearer the agent) and the bed's where its mask bled
    # touching it: one DBSCAN cluster with the bed, whose nearest point was the plant's
    plant = np.concatenate([blob((2.45, 0.5, 0.0), size=0.4, n=3500, seed=1), bed[:3000]])
    assert g.add_detection("plant", 0.6, plant, 2, POSE) == oid and g.get(oid).label == "bed"
    gx, _ = g.goal_point(oid, (0.0, 0.0))
    assert gx == pytest.approx(2.7, abs=0.06)  # the bed's near face, not the plant's 2.25
    cx, cz = g.core_point(oid)
    assert (cx, cz) == pytest.approx((3.0, 0.0), abs=0.06)  # the bed itself: its centre, not its edge
    # relabelled by the votes: the goal follows the new label's points
    g.add_detection("plant", 0.9, plant, 3, POSE)
    assert g.get(oid).label == "plant"
    gx, _ = g.goal_point(oid, (0.0, 0.0))
    assert gx == pytest.approx(2.25, abs=0.06)


def test_objects_bridged_by_a_detection_merge() -> None:
    g = ObjectGraph()
    a = g.add_detection("table", 0.8, blob((3.0, 0.5, 0.0)), 1, POSE)
    b = g.add_detection("table", 0.8, blob((3.0, 0.5, 1.0), seed=1), 2, POSE)
    assert a != b
    c = g.add_detection("table", 0.8, blob((3.0, 0.5, 0.5), size=1.4, n=5000, seed=2), 3, POSE)
    assert c == a and len(g) == 1
    assert g.get(a).n_detections == 3
    assert g.get(a).merged_ids == [b]  # the survivor names what it absorbed (a target's id may be among them)
    assert g.to_message()[0]["merged_ids"] == [b]


def test_merged_ids_carry_over_a_chain_of_merges() -> None:
    g = ObjectGraph()
    a = g.add_detection("table", 0.8, blob((3.0, 0.5, 0.0)), 1, POSE)
    b = g.add_detection("table", 0.8, blob((3.0, 0.5, 1.0), seed=1), 2, POSE)
    c = g.add_detection("table", 0.8, blob((3.0, 0.5, 2.0), seed=3), 3, POSE)
    g.add_detection("table", 0.8, blob((3.0, 0.5, 1.5), size=1.4, n=5000, seed=2), 4, POSE)  # b and c meet
    assert len(g) == 2 and g.get(b).merged_ids == [c]
    g.add_detection("table", 0.8, blob((3.0, 0.5, 0.5), size=1.4, n=5000, seed=4), 5, POSE)  # then a and b
    assert len(g) == 1 and g.get(a).merged_ids == [b, c]


def test_message_is_plain_and_msgpack_able() -> None:
    msgpack = pytest.importorskip("msgpack")
    g = ObjectGraph()
    oid = g.add_detection("chair", 0.8, blob(CHAIR), 1, POSE)
    msg = g.to_message(agent_xz=(0.0, 0.0))
    assert msgpack.unpackb(msgpack.packb(msg)) == msg
    (m,) = msg
    assert m["id"] == oid and m["label"] == "chair" and m["score"] == pytest.approx(0.8)
    assert m["n_views"] == 1 and m["confirmed"] is False and m["blacklisted"] is False
    assert m["centroid"] == pytest.approx(list(CHAIR), abs=0.03)
    assert m["goal"][0] == pytest.approx(2.8, abs=0.06)
    assert m["core"] == pytest.approx([CHAIR[0], CHAIR[2]], abs=0.03)
    assert g.to_message()[0]["goal"] is None and g.to_message()[0]["core"] is None
