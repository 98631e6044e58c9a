"""Pinhole camera intrinsics from a horizontal field of view (square pixels, centred principal point)."""

from __future__ import annotations

import math
from typing import NamedTuple


class Intrinsics(NamedTuple):
    f: float  # focal length in pixels
    cx: float
    cy: float


def intrinsics(width: int, height: int, hfov_deg: float) -> Intrinsics:
    """(f, cx, cy) of a square-pixel pinhole camera with the given horizontal field of view."""
    return Intrinsics((width / 2) / math.tan(math.radians(hfov_deg) / 2), width / 2, height / 2)
