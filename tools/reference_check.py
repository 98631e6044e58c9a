"""How far the torch runner is from TF.js on the stored fixtures (tests/stages/detect/fixtures).

The fixtures are TF.js outputs (pure-JS CPU backend) of human's CenterNet, written by
tools/tfjs_reference/make_fixtures.py; `max_abs_err_vs_reference` is what the perception benchmark
reports and the tests bound.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.errors import UserError
from stages.detect.centernet_model import DETECTIONS, KEYPOINTS, OUTPUTS, WH, centernet_outputs
from stages.detect.tfjs import GraphModel

FIXTURES = Path(__file__).resolve().parents[1] / "tests" / "stages" / "detect" / "fixtures"
FIXTURE_NAMES = ("render_a", "render_b", "noise", "gradient", "render_small")
# COCO labels a furnished apartment can plausibly show.
INDOOR_LABELS = ("chair", "couch", "potted plant", "bed", "dining table", "toilet", "tv", "sink", "refrigerator",
                 "oven", "microwave", "laptop", "vase", "clock", "book", "bench", "bottle", "cup", "bowl")


@dataclass
class Fixture:
    name: str
    rgb: np.ndarray  # (H, W, 3) uint8
    ref: dict[str, np.ndarray]  # the npz arrays: detections, and (512x512 inputs) wh, kp_max, kp_idx, kp_val


def load_fixtures(root: Path = FIXTURES) -> list[Fixture]:
    """The stored inputs and TF.js outputs; UserError naming what is missing."""
    out = []
    for name in FIXTURE_NAMES:
        png, npz = root / f"{name}.png", root / f"{name}.npz"
        if not png.exists() or not npz.exists():
            raise UserError(f"TF.js fixture {name} missing in {root}: run tools/tfjs_reference/make_fixtures.py")
        bgr = cv2.imread(str(png), cv2.IMREAD_COLOR)
        if bgr is None:
            raise UserError(f"{png.name}: not a readable PNG")
        with np.load(npz) as z:
            ref = {k: z[k] for k in z.files}
        out.append(Fixture(name, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), ref))
    return out


def fixture_errors(model: GraphModel, fix: Fixture) -> dict[str, float]:
    """Max abs error per output part for one fixture: boxes, scores, classes, keypoints, wh."""
    got = centernet_outputs(model, fix.rgb, OUTPUTS if "wh" in fix.ref else (DETECTIONS,))
    det, ref = got[DETECTIONS][0], fix.ref["detections"]
    err = {"boxes": float(np.abs(det[:, :4] - ref[:, :4]).max()),
           "scores": float(np.abs(det[:, 4] - ref[:, 4]).max()),
           "classes": float(np.abs(det[:, 5] - ref[:, 5]).max())}
    if "wh" in fix.ref:
        kp = got[KEYPOINTS][0]
        err["keypoints"] = max(float(np.abs(kp.max(axis=-1) - fix.ref["kp_max"]).max()),
                               float(np.abs(kp.reshape(-1)[fix.ref["kp_idx"]] - fix.ref["kp_val"]).max()))
        err["wh"] = float(np.abs(got[WH][0] - fix.ref["wh"]).max())
    return err


def reference_errors(model: GraphModel, root: Path = FIXTURES) -> dict[str, dict[str, float]]:
    """`fixture_errors` for every stored fixture, by fixture name."""
    return {fix.name: fixture_errors(model, fix) for fix in load_fixtures(root)}


def max_abs_err_vs_reference(model: GraphModel) -> float:
    """Max abs error over detections, keypoints and wh of all fixtures (TF.js is the reference)."""
    return max(v for errs in reference_errors(model).values() for v in errs.values())
