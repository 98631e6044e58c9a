"""The look: the CPU STAND-IN for "the VLM looks at the crop" (seed paper, "Object memory and
verification"), pure (numpy, OpenCV, torch through the detector; no runtime).

RTNav shows its VLM the candidate's best view with an expanded red box and asks whether it is the
target. The VLM that runs on this CPU (Gemma 3 270M) reads words only, so it cannot look. The look
is what this CPU can do instead: the detector itself takes a second, closer look. The candidate's
box, expanded by `expand` of its width and height on each side (`pictures.expand_box`; 0.5, wider
than the VLM picture's 0.15: chosen on the calibration set), is cut from the frame and re-detected
on its own, scaled up to
the runner's full input (512 x 512 for `reference`: the object then fills the input instead of
tens of pixels of a 320 x 240 frame), and the label's channel of the class heatmap is read out
(`centernet.query_readout`, at `floor`).

The rule (`score_view`): the best score of a detection of the label whose box covers the crop's
centre; 0 when there is none. The centre, because the crop is the candidate's box grown evenly on
every side: its centre is the candidate's, while the margin may show a neighbour of the same label
(two chairs side by side) which must not vouch for it. The heatmap peak's own value, because it is
the detector's confidence in that label at full resolution, whichever label wins the top-k.

Across the object's views (`score`): the `aggregate` of the views' scores, `max` by default. The
views are the object's successive best views (the mapper's highest-scored detection so far, so a
later one is a better-seen one): the best look decides, as any one accepted VLM verification
accepts an object; a false candidate is kept out by the accept threshold (calibrated by
`python -m stages.planning.calibrate`), and rejections are counted per look by the planner.
`mean` weighs every view alike.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal, get_args

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from stages.detect.configs import CenterNetConfig
from stages.planning.pictures import expand_box

if TYPE_CHECKING:
    from stages.detect.centernet import CenterNetDetector

Box = tuple[float, float, float, float]
LOOK_EXPAND = 0.5
# stages.detect.centernet.RUNNER_NAMES, read off the light config (checked equal by the tests), so
# that validating a graph does not import torch
RUNNER_NAMES: tuple[str, ...] = get_args(CenterNetConfig.model_fields["runner"].annotation)


class LookConfig(BaseModel):
    """How the look crops, reads out and aggregates (the looker stage's `look` param)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    runner: str = "reference"  # a CenterNet runner preset (centernet.RUNNER_NAMES)
    # of the box's width/height, each side: 0.5, not the VLM picture's EXPAND_FRACTION (0.15), measured on
    # the calibration set (226 val candidates): recall 0.78 against 0.65 at precision 0.90 (the variants
    # side by side, before the final run's 0.79) (the object
    # blown up to fill the input loses the context the detector needs)
    expand: float = Field(default=LOOK_EXPAND, ge=0, le=2)
    floor: float = Field(default=0.02, ge=0, le=1)  # the readout's lowest peak counted (under it: 0)
    # a crop narrower or shorter than this grows about its centre (within the frame): a 10-px box
    # scaled 50 times shows the model blur, not an object
    min_side_px: int = Field(default=32, ge=1)
    aggregate: Literal["max", "mean"] = "max"  # the object's score across its views

    @field_validator("runner")
    @classmethod
    def _known_runner(cls, v: str) -> str:
        if v not in RUNNER_NAMES:
            raise ValueError(f"must be one of {', '.join(RUNNER_NAMES)}, not {v!r}")
        return v


def crop_box(box: Sequence[float], w: int, h: int, expand: float, min_side_px: int) -> tuple[int, int, int, int]:
    """The crop of a w x h frame for `box`: the VLM picture's expanded box (inclusive pixel bounds),
    grown about its centre to at least min_side_px a side where the frame allows."""
    x1, y1, x2, y2 = expand_box(box, w, h, fraction=expand)

    def grow(a: int, b: int, size: int) -> tuple[int, int]:
        need = min(min_side_px, size) - (b - a + 1)
        if need <= 0:
            return a, b
        a = a - need // 2
        b = b + need - need // 2
        if a < 0:
            a, b = 0, b - a
        if b > size - 1:
            a, b = a - (b - size + 1), size - 1
        return max(0, a), b

    x1, x2 = grow(x1, x2, w)
    y1, y2 = grow(y1, y2, h)
    return x1, y1, x2, y2


class Looker:
    """The second, closer look of the detector at a candidate (see the module docstring)."""

    def __init__(self, cfg: LookConfig, detector: CenterNetDetector | None = None) -> None:
        from stages.detect.centernet import CenterNetDetector, resolve_runner

        self.cfg = cfg
        if detector is None:
            detector = CenterNetDetector(runner=cfg.runner)
        elif detector.runner != resolve_runner(cfg.runner):
            raise ValueError(f"look: the detector runs {detector.runner!r}, the config asks for {cfg.runner!r}")
        self.detector = detector

    def crop(self, rgb: np.ndarray, box: Box) -> tuple[np.ndarray, tuple[int, int, int, int]]:
        """The crop the look re-detects, and its bounds in the frame (inclusive)."""
        h, w = rgb.shape[:2]
        x1, y1, x2, y2 = crop_box(box, w, h, self.cfg.expand, self.cfg.min_side_px)
        return np.ascontiguousarray(rgb[y1:y2 + 1, x1:x2 + 1]), (x1, y1, x2, y2)

    def score_view(self, rgb: np.ndarray, box: Box, label: str) -> float:
        """One view's look score in [0, 1]: the best readout score of `label` at the crop's centre."""
        from stages.detect.base import FrameInput
        from stages.detect.centernet import COCO_LABELS, query_readout

        if label not in COCO_LABELS:
            raise ValueError(f"look: {label!r} is not a CenterNet (COCO) label")
        crop, _ = self.crop(np.asarray(rgb), box)
        heads = self.detector.heads(FrameInput(crop))
        det = query_readout(heads, {COCO_LABELS.index(label): self.cfg.floor})
        if len(det) == 0:
            return 0.0
        ch, cw = crop.shape[:2]
        cx, cy = cw / 2, ch / 2
        b = det.boxes
        covers = (b[:, 0] <= cx) & (cx <= b[:, 2]) & (b[:, 1] <= cy) & (cy <= b[:, 3])
        return float(np.clip(det.scores[covers].max(), 0.0, 1.0)) if covers.any() else 0.0

    def score(self, views: Sequence[tuple[np.ndarray, Box]], label: str) -> float:
        """The object's look score across its views (frame, box): `aggregate` of score_view; 0 with none."""
        return aggregate([self.score_view(rgb, box, label) for rgb, box in views], self.cfg.aggregate)


def aggregate(scores: Sequence[float], how: str = "max") -> float:
    """The object's score from its views' scores (the rule `Looker.score` applies); 0 with none."""
    if not scores:
        return 0.0
    return float(max(scores)) if how == "max" else float(np.mean(scores))
