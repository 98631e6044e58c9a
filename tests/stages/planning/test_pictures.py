"""The planner's pictures for the VLM: the candidate's best view with its expanded box in red (the
frame's own pixels inside it), a larger frame scaled down to fit the request ring, never cut; and the
verify request that carries it, with the competing labels."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.stage import received
from stages.common import messages as m
from stages.common.robot import heading_to
from stages.planning.pictures import (
    EXPAND_FRACTION,
    EXPAND_MIN_PX,
    LINE_PX,
    expand_box,
    look_towards,
    project,
    verify_picture,
)
from stages.planning.stage import PlannerStage
from tests.stages.builders import (
    LOOK_H,
    LOOK_W,
    candidate,
    look,
    noise_frame,
    objects_with_views,
    planner_with_pictures,
    state,
)

RED = np.array([255, 0, 0], np.uint8)


def ring_is_red_inside_is_the_frame(pic: np.ndarray, frame: np.ndarray, box: tuple[int, int, int, int]) -> None:
    x1, y1, x2, y2 = box
    for edge in (pic[y1, x1:x2 + 1], pic[y2, x1:x2 + 1], pic[y1:y2 + 1, x1], pic[y1:y2 + 1, x2],
                 pic[y1 + LINE_PX - 1, x1:x2 + 1], pic[y1:y2 + 1, x2 - LINE_PX + 1]):
        assert (edge == RED).all()
    inner = (slice(y1 + LINE_PX, y2 + 1 - LINE_PX), slice(x1 + LINE_PX, x2 + 1 - LINE_PX))
    assert np.array_equal(pic[inner], frame[inner])
    outside = np.ones(pic.shape[:2], bool)
    outside[y1:y2 + 1, x1:x2 + 1] = False
    assert np.array_equal(pic[outside], frame[outside])  # nothing drawn elsewhere


def test_the_box_is_expanded_by_the_rule_and_clipped_to_the_frame() -> None:
    x1, y1, x2, y2 = expand_box((100, 80, 180, 150), 320, 240)
    assert (x1, x2) == (100 - round(EXPAND_FRACTION * 80), 180 + round(EXPAND_FRACTION * 80))
    assert (y1, y2) == (int(np.floor(80 - EXPAND_FRACTION * 70)), int(np.ceil(150 + EXPAND_FRACTION * 70)))
    assert expand_box((2, 3, 10, 12), 320, 240)[:2] == (0, 0)  # small box: the minimum margin, clipped
    assert expand_box((300, 200, 319, 239), 320, 240)[2:] == (319, 239)
    assert expand_box((50, 50, 60, 60), 320, 240) == (50 - EXPAND_MIN_PX, 50 - EXPAND_MIN_PX, 60 + EXPAND_MIN_PX,
                                                        60 + EXPAND_MIN_PX)


def test_the_picture_is_the_frame_with_a_red_ring_and_a_large_frame_is_scaled_to_fit() -> None:
    frame = noise_frame(240, 320)
    pic, im = verify_picture(frame, (100, 80, 180, 150), 42, 240, 320)
    assert pic.shape == (240, 320, 3) and (im.h, im.w, im.frame_id, im.scale) == (240, 320, 42, 1.0)
    ring_is_red_inside_is_the_frame(pic, frame, im.box)
    big = noise_frame(480, 640, seed=1)
    pic, im = verify_picture(big, (200, 160, 360, 300), 5, 240, 320)
    assert pic.shape == (240, 320, 3) and im.scale == 0.5  # scaled down whole, aspect kept
    assert im.box == expand_box((100, 80, 180, 150), 320, 240)
    tall, imt = verify_picture(noise_frame(480, 320, seed=2), (0, 0, 10, 10), 6, 240, 320)
    assert tall.shape == (240, 160, 3) and (imt.h, imt.w) == (240, 160)


def test_a_verify_request_carries_the_best_view_with_its_box_and_the_competing_labels() -> None:
    planner = planner_with_pictures()
    frame = noise_frame()
    views = np.zeros((2, 240, 320, 3), np.uint8)
    views[1] = frame
    obj = candidate(row=1, other_labels=("bed", "couch", "chair"))
    near = m.MapObject(id=8, label="table", score=0.6, centroid=(0.5, 0.4, -3.0), n_views=1, confirmed=False,
                       blacklisted=False, provisional=False, goal=None)
    out = planner.step({"state": state(0), "frontiers": None, "objects": objects_with_views([obj, near], views),
                        "nav_status": None, "vlm_answers": []})
    (req,) = out["vlm_requests"]
    r: m.VlmRequestMeta = req.meta
    assert r.kind == "verify" and r.competing == ["bed", "chair", "table"]  # not its own label, not a target's
    assert r.image is not None and (r.image.h, r.image.w, r.image.frame_id) == (240, 320, 42)
    pic = req.arrays["image"]
    assert pic.shape == (240, 320, 3)
    assert r.image.box == expand_box(obj.best_view.box, 320, 240)
    ring_is_red_inside_is_the_frame(pic, frame, r.image.box)


def test_without_a_view_row_or_a_picture_array_a_request_is_words_only() -> None:
    planner = planner_with_pictures()
    views = np.zeros((2, 240, 320, 3), np.uint8)
    out = planner.step({"state": state(0), "frontiers": None, "nav_status": None, "vlm_answers": [],
                        "objects": objects_with_views([candidate(row=-1)], views)})
    (req,) = out["vlm_requests"]
    assert req.meta.image is None and not req.arrays["image"].any()  # zeros: the ring's cell is fixed-size
    plain = PlannerStage.for_test(dims={"F": 8})  # the ring declares no picture
    out = plain.step({"state": state(0), "frontiers": None, "nav_status": None, "vlm_answers": [],
                      "objects": received({}, objects_with_views([candidate()], views).meta)})
    (req,) = out["vlm_requests"]
    assert req.meta.image is None and req.arrays == {}


def test_a_floor_point_projects_where_the_camera_sees_it() -> None:
    lk = look(0, 1)  # at the origin facing -z, level, 0.88 m up
    u, v = project((0.0, -2.0), lk, 80, 60)
    f = 40 / np.tan(np.radians(79.0) / 2)
    assert u == pytest.approx(39.5) and v == pytest.approx(30 + f * 0.88 / 2 - 0.5)
    assert project((-1.0, -2.0), lk, 80, 60)[0] < 39.5  # to the left
    assert project((0.0, 2.0), lk, 80, 60) is None  # behind


def test_each_frontier_gets_the_newest_look_that_sees_it() -> None:
    east = heading_to(1.0, 0.0)
    looks = [look(0, 5), look(1, 9, yaw=east), look(2, 7)]
    assert look_towards((0.0, -3.0), looks)[0].frame_id == 7
    assert look_towards((3.0, 0.2), looks)[0].frame_id == 9
    lk, off = look_towards((-3.0, 0.0), looks[:1])  # nothing faces west: the nearest, and the side it lies on
    assert lk.frame_id == 5 and off > 0


def test_a_choose_request_carries_one_numbered_panel_per_frontier() -> None:
    planner = planner_with_pictures()
    looks_rgb = np.zeros((4, LOOK_H, LOOK_W, 3), np.uint8)
    looks_rgb[0] = (0, 0, 200)  # facing -z: blue
    looks_rgb[1] = (0, 200, 0)  # facing +x: green
    looks = [look(0, 3), look(1, 4, yaw=heading_to(1.0, 0.0))]
    ob = objects_with_views([], np.zeros((2, 240, 320, 3), np.uint8), looks=looks, looks_rgb=looks_rgb)
    for step in range(14):  # the start spin, turned by hand: 30 deg a state
        st = state(step, pose=(0.0, 0.0, np.radians(30) * step, 0.0))
        planner.step({"state": st, "frontiers": None, "objects": ob, "nav_status": None, "vlm_answers": []})
    fr = received({"waypoints": np.array([[0.0, -2.0], [3.0, 0.0]] + [[0.0, 0.0]] * 6)},
                  m.FrontiersMeta(index=0, episode="e", n=2, lengths_m=[1.0, 1.0], total=2))
    out = planner.step({"state": state(20), "frontiers": fr, "objects": ob, "nav_status": None, "vlm_answers": []})
    (req,) = out["vlm_requests"]
    r: m.VlmRequestMeta = req.meta
    assert r.kind == "choose" and r.image is not None and r.image.panels == len(r.points) == 2
    pic = req.arrays["image"][: r.image.h, : r.image.w]
    assert r.image.w == 2 * r.image.h * 4 // 3  # two 4:3 panels side by side, fitted to 320 x 240
    panels = [pic[:, : r.image.w // 2], pic[:, r.image.w // 2:]]
    for p, pt in zip(panels, r.points, strict=True):
        red = (p == RED).all(axis=-1)
        assert red.sum() > 50  # the line, the arrow and the number
        colour = 2 if pt[1] < -1 else 1  # the frontier ahead is seen blue (look 0), the one east green (look 1)
        rest = p[~red]
        assert (rest[:, colour] == 200).mean() > 0.8
