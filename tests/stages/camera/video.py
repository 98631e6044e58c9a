"""Test videos that say which frame is which: written with cv2.VideoWriter (MJPG in .avi).

Frame i: the top half grey at level STEP * i (luma survives JPEG within a level or two), the
bottom half pure blue (BGR 255, 0, 0: a reader that forgets BGR -> RGB shows it red).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

STEP = 6  # grey levels per frame index: 40 frames fit in 0..234


def frame_image(i: int, width: int = 160, height: int = 120) -> np.ndarray:
    """Frame i as BGR (what cv2.VideoWriter takes)."""
    img = np.zeros((height, width, 3), np.uint8)
    img[: height // 2] = STEP * i
    img[height // 2:] = (255, 0, 0)
    return img


def write_video(path: Path, frames: int = 40, fps: float = 20.0, width: int = 160, height: int = 120) -> Path:
    assert STEP * (frames - 1) <= 255, "too many frames to tell apart"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (width, height))
    assert out.isOpened(), "OpenCV cannot write MJPG here"
    for i in range(frames):
        out.write(frame_image(i, width, height))
    out.release()
    return path


def index_of(rgb: np.ndarray) -> int:
    """Which frame an RGB image is (from its top half's grey level, sampled away from the edges)."""
    h, w = rgb.shape[:2]
    return round(float(rgb[h // 8: 3 * h // 8, w // 4: 3 * w // 4].mean()) / STEP)


def bottom_pixel(rgb: np.ndarray) -> tuple[int, int, int]:
    """An RGB pixel inside the blue half."""
    h, w = rgb.shape[:2]
    return tuple(int(v) for v in rgb[3 * h // 4, w // 2])
