"""Box-prompted object masks from depth: a STAND-IN for MobileSAM, whose weights no registry here
carries. Given a box, the object is taken to be the depth layer at the box's centre: the pixels
inside the box whose depth lies within a tolerance of the centre region's median depth, kept as
the connected region that overlaps the centre. Floor pixels (from depth, camera height and pitch)
are never the object: an object's base shares its depth with the floor around it. Scored against
the simulator's instance masks by IoU in `python -m bench.perception`.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from stages.mapping.projection import intrinsics


def floor_pixels(depth: np.ndarray, hfov_deg: float, camera_height: float, pitch: float = 0.0,
                 min_height: float = 0.03) -> np.ndarray:
    """Bool (H, W): pixels whose surface lies less than `min_height` above the floor."""
    h, w = depth.shape
    f, _cx, cy = intrinsics(w, h, hfov_deg)
    v = (np.arange(h) + 0.5 - cy)[:, None]
    y_cam, z_cam = -(v / f) * depth, -depth
    height = camera_height + math.cos(pitch) * y_cam - math.sin(pitch) * z_cam
    return height < min_height


def box_mask(depth: np.ndarray, box: np.ndarray | tuple[float, float, float, float], tolerance_m: float = 0.3,
             relative: float = 0.1, centre_frac: float = 0.4, min_depth: float | None = None,
             max_depth: float | None = None, floor: np.ndarray | None = None) -> np.ndarray:
    """Bool (H, W) mask of the object in `box` (x1, y1, x2, y2 pixels; x2/y2 exclusive).

    The depth band is median +- (tolerance_m + relative * median) of the central `centre_frac` of
    the box, so the band widens with range as depth noise and object size in depth do. Pixels at
    the clip limits `min_depth`/`max_depth` (too near, or no return: their depth is not the
    surface's) and `floor` pixels (see floor_pixels) are never the object.
    """
    h, w = depth.shape
    x1, y1, x2, y2 = (round(float(v)) for v in box)
    x1, y1, x2, y2 = max(0, x1), max(0, y1), min(w, x2), min(h, y2)
    mask = np.zeros((h, w), bool)
    if x2 <= x1 or y2 <= y1:
        return mask
    crop = depth[y1:y2, x1:x2]
    valid = np.isfinite(crop) & (crop > 0)
    if min_depth is not None:
        valid &= crop > min_depth + 1e-3
    if max_depth is not None:
        valid &= crop < max_depth - 1e-3
    if floor is not None:
        valid &= ~floor[y1:y2, x1:x2]
    ch, cw = crop.shape
    my, mx = int(ch * (1 - centre_frac) / 2), int(cw * (1 - centre_frac) / 2)
    centre = np.zeros_like(valid)
    centre[my:ch - my or ch, mx:cw - mx or cw] = True
    ref = crop[centre & valid]
    if ref.size == 0:
        return mask
    d = float(np.median(ref))
    band = valid & (np.abs(crop - d) <= tolerance_m + relative * d)
    n, comp = cv2.connectedComponents(band.astype(np.uint8), connectivity=4)
    if n <= 1:
        return mask
    counts = np.bincount(comp[centre & band], minlength=n)
    counts[0] = 0
    if counts.max() == 0:
        return mask
    mask[y1:y2, x1:x2] = comp == int(counts.argmax())
    return mask


def detection_masks(depth: np.ndarray, boxes: np.ndarray, hfov_deg: float, camera_height: float, pitch: float,
                    max_depth: float, derive: bool = True) -> np.ndarray:
    """Bool (N, H, W): each box's object mask from depth (`box_mask`, the floor excluded), or with
    `derive` off the box itself. Near-clip pixels stay in (measured: excluding them lowers the IoU,
    0.74 -> 0.73); back-projection drops them anyway."""
    h, w = depth.shape
    masks = np.zeros((len(boxes), h, w), bool)
    if derive and len(boxes):
        floor = floor_pixels(depth, hfov_deg, camera_height, pitch)
        for i, box in enumerate(boxes):
            masks[i] = box_mask(depth, box, max_depth=max_depth, floor=floor)
        return masks
    for i, box in enumerate(boxes):
        x1, y1, x2, y2 = (round(float(v)) for v in box)
        masks[i, max(0, y1):max(0, y2), max(0, x1):max(0, x2)] = True
    return masks


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else 0.0
