"""Box-prompted depth masks (the MobileSAM stand-in)."""

from __future__ import annotations

import numpy as np

from stages.detect.masks import box_mask, mask_iou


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
