"""Box-prompted depth masks (the MobileSAM stand-in)."""

from __future__ import annotations

import math

import numpy as np

from stages.detect.masks import box_mask, floor_pixels, mask_iou


def test_object_in_front_of_a_wall_is_separated_from_it() -> None:
    depth = np.full((60, 80), 4.0, np.float32)  # wall
    depth[20:40, 30:50] = 2.0  # object
    depth[0:10, 0:80] = 2.0  # something else at the same depth, outside the box
    truth = depth == 2.0
    truth[0:10] = False
    mask = box_mask(depth, (25, 15, 55, 45))
    assert mask_iou(mask, truth) == 1.0


def test_no_return_pixels_are_never_the_object() -> None:
    depth = np.full((20, 20), 5.0, np.float32)
    assert not box_mask(depth, (5, 5, 15, 15), max_depth=5.0).any()
    assert not box_mask(depth, (15, 15, 5, 5)).any()  # empty box


def test_iou() -> None:
    a = np.zeros((4, 4), bool)
    b = np.zeros((4, 4), bool)
    a[:2] = True
    b[1:3] = True
    assert mask_iou(a, b) == 4 / 12
    assert mask_iou(np.zeros((2, 2), bool), np.zeros((2, 2), bool)) == 0.0


def test_the_floor_around_an_object_base_is_left_out() -> None:
    h = w = 40
    f = (w / 2) / math.tan(math.radians(90) / 2)
    v = np.arange(h) + 0.5 - h / 2
    with np.errstate(divide="ignore"):
        floor_depth = np.where(v > 0, 0.88 * f / np.maximum(v, 1e-9), 5.0)  # level camera, 0.88 m up
    depth = np.repeat(floor_depth[:, None], w, axis=1).astype(np.float32)
    obj = np.zeros((h, w), bool)
    obj[14:29, 15:25] = True  # a box standing on the floor 2 m away: its base meets the floor at row 28
    depth[obj] = 2.0
    floor = floor_pixels(depth, 90.0, 0.88)
    assert floor[29:, 15:25].all() and not floor[obj].any()
    with_floor = box_mask(depth, (13, 12, 27, 34))
    without = box_mask(depth, (13, 12, 27, 34), floor=floor)
    assert mask_iou(without, obj) == 1.0 and mask_iou(with_floor, obj) < 1.0
