"""The detector stage on its own: obs in, padded detections with masks, depth and pose out."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from pipeline.stage import StageContext
from shm import ArraySpec, Message, MessageSpec
from shm.layout import CellLayout
from stages.detect.base import Detections
from stages.detect.semantic import SemanticParams
from stages.detect.stage import DetectParams, DetectStage
from stages.sim.scene import CATEGORY_ID

H, W, K = 24, 32, 4
OBS = MessageSpec((ArraySpec("rgb", "uint8", (H, W, 3)), ArraySpec("depth", "float32", (H, W)),
                   ArraySpec("pose", "float64", (4,)), ArraySpec("instance", "int32", (H, W)),
                   ArraySpec("category", "int32", (H, W))), meta_max=512)
DETS = MessageSpec((ArraySpec("boxes", "float32", (K, 4)), ArraySpec("scores", "float32", (K,)),
                    ArraySpec("masks", "bool", (K, H, W)), ArraySpec("depth", "float32", (H, W)),
                    ArraySpec("pose", "float64", (4,))), meta_max=2048)


def obs(index: int, category: str) -> Message:
    inst = np.zeros((H, W), np.int32)
    inst[5:15, 8:20] = 7
    cat = np.where(inst == 7, CATEGORY_ID["couch"], 0).astype(np.int32)
    depth = np.full((H, W), 4.0, np.float32)
    depth[inst == 7] = 2.0
    arrays = {"rgb": np.zeros((H, W, 3), np.uint8), "depth": depth, "pose": np.array([1.0, 2.0, 0.5, 0.0]),
              "instance": inst, "category": cat}
    meta = {"index": index, "episode": str(index), "category": category, "done": False,
            "camera": {"hfov_deg": 79.0, "height": 0.88, "min_depth": 0.5, "max_depth": 5.0}}
    return Message(1, 0, 0.0, 1, meta, arrays)


def stage(caplog: pytest.LogCaptureFixture) -> DetectStage:
    p = DetectParams(backend="semantic", semantic=SemanticParams(p_max=1.0, area50=1e-9, confusion=0.0, jitter=0.0,
                                                                  false_positives=0.0))
    DetectStage.check_channels({"obs": OBS}, {"detections": DETS}, p)
    s = DetectStage()
    s.setup(StageContext("detect", "r", p, "real", None, 100.0, {"obs": OBS}, {"detections": DETS}, 1,
                         logging.getLogger("detect")))
    return s


def test_publishes_boxes_masks_and_the_frame_they_came_from(caplog: pytest.LogCaptureFixture) -> None:
    s = stage(caplog)
    out = s.step({"obs": obs(0, "sofa")})["detections"]
    assert out.meta["n"] == 1 and out.meta["labels"] == ["couch"] and out.meta["target_labels"] == ["couch"]
    assert out.arrays["boxes"].shape == (K, 4)
    np.testing.assert_allclose(out.arrays["boxes"][0], [8, 5, 20, 15])
    assert out.arrays["masks"][0].sum() == 120 and not out.arrays["masks"][1:].any()
    np.testing.assert_array_equal(out.arrays["pose"], [1.0, 2.0, 0.5, 0.0])
    CellLayout.of(DETS).check_arrays(out.arrays, "detections")  # fits the channel exactly


def test_unmatched_target_is_logged_once_per_episode(caplog: pytest.LogCaptureFixture) -> None:
    s = stage(caplog)
    with caplog.at_level(logging.WARNING):
        s.step({"obs": obs(0, "fireplace")})
        s.step({"obs": obs(0, "fireplace")})
    assert sum("matches no label" in r.message for r in caplog.records) == 1
    assert s.step({"obs": obs(0, "fireplace")})["detections"].meta["target_labels"] == []


def test_channel_shape_mismatch_is_refused() -> None:
    bad = MessageSpec((ArraySpec("boxes", "float32", (K, 4)),), meta_max=64)
    with pytest.raises(ValueError, match="wrong or missing"):
        DetectStage.check_channels({"obs": OBS}, {"detections": bad}, DetectParams(backend="semantic"))


def test_missing_weights_are_refused_when_the_graph_is_checked(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.delenv("RTNAV_OWLV2_DIR", raising=False)
    with pytest.raises(ValueError, match="no weights folder"):
        DetectStage.check_channels({"obs": OBS}, {"detections": DETS}, DetectParams(backend="owlv2"))
    monkeypatch.setenv("RTNAV_CACHE", str(tmp_path))
    with pytest.raises(ValueError, match="CenterNet weights missing"):
        DetectStage.check_channels({"obs": OBS}, {"detections": DETS}, DetectParams(backend="centernet"))


class FakeCenterNet:
    """Stands in for the centernet backend: records the queries the stage sets."""

    name = "centernet"
    threshold = 0.25

    def __init__(self) -> None:
        self.queries: list[list[str]] = []

    @property
    def vocabulary(self) -> tuple[str, ...]:
        from stages.detect.centernet_model import COCO_LABELS

        return COCO_LABELS

    def set_queries(self, queries: list[str]) -> None:
        self.queries.append(list(queries))

    def detect(self, frame) -> Detections:
        return Detections()


def test_centernet_is_queried_with_the_episode_target() -> None:
    # the episode hook alone (no channels, no runner): the stage API around it is being reworked
    from types import SimpleNamespace

    fake = FakeCenterNet()
    s = DetectStage.__new__(DetectStage)
    s.detector, s.p, s.ctx = fake, DetectParams(backend="centernet"), SimpleNamespace(log=logging.getLogger("t"))
    s._new_episode("sofa")
    s._new_episode("fireplace")
    assert fake.queries == [["couch"], []]  # an unmatched target clears the queries
    assert s.target_labels == ()
