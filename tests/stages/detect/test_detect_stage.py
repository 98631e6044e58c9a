"""The detector stage on its own: obs in, padded detections with masks, depth and pose out."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from pipeline.ports import PortError, check_ports
from pipeline.stage import Received, received
from shm import ArraySpec, MessageSpec
from shm.layout import CellLayout
from stages.common import messages as m
from stages.common.categories import CATEGORY_ID
from stages.detect.base import Detections
from stages.detect.configs import CenterNetConfig, Owlv2Config, SemanticConfig
from stages.detect.stage import DetectParams, DetectStage
from tests.stages.builders import CAMERA, LIMITS

H, W, K = 24, 32, 4


def obs(index: int, category: str) -> Received:
    inst = np.zeros((H, W), np.int32)
    inst[5:15, 8:20] = 7
    cat = np.where(inst == 7, CATEGORY_ID["couch"], 0).astype(np.int32)
    depth = np.full((H, W), 4.0, np.float32)
    depth[inst == 7] = 2.0
    arrays = {"rgb": np.zeros((H, W, 3), np.uint8), "depth": depth, "pose": np.array([1.0, 2.0, 0.5, 0.0]),
              "instance": inst, "category": cat}
    meta = m.ObsMeta(index=index, episode=str(index), step=1, scene="s", category=category, sim_time=0.0, done=False,
                     cmd_step=-1, collided=False, limits=LIMITS, camera=CAMERA)
    return received(arrays, meta)


def stage(caplog: pytest.LogCaptureFixture) -> DetectStage:
    p = DetectParams(backend=SemanticConfig(p_max=1.0, area50=1e-9, confusion=0.0, jitter=0.0, false_positives=0.0))
    return DetectStage.for_test(p, {"H": H, "W": W, "K": K})


def test_publishes_boxes_masks_and_the_frame_they_came_from(caplog: pytest.LogCaptureFixture) -> None:
    s = stage(caplog)
    out = s.step({"obs": obs(0, "sofa")})["detections"]
    assert out.meta.n == 1 and out.meta.labels == ["couch"] and out.meta.target_labels == ["couch"]
    assert out.meta.vocabulary == "categories"  # the backend's label set, for the planner
    assert out.arrays["boxes"].shape == (K, 4)
    np.testing.assert_allclose(out.arrays["boxes"][0], [8, 5, 20, 15])
    assert out.arrays["masks"][0].sum() == 120 and not out.arrays["masks"][1:].any()
    np.testing.assert_array_equal(out.arrays["pose"], [1.0, 2.0, 0.5, 0.0])
    CellLayout.of(s.ctx.writes["detections"]).check_arrays(out.arrays, "detections")  # fits the channel exactly


def test_unmatched_target_is_logged_once_per_episode(caplog: pytest.LogCaptureFixture) -> None:
    s = stage(caplog)
    with caplog.at_level(logging.WARNING):
        s.step({"obs": obs(0, "fireplace")})
        s.step({"obs": obs(0, "fireplace")})
    assert sum("matches no label" in r.message for r in caplog.records) == 1
    assert s.step({"obs": obs(0, "fireplace")})["detections"].meta.target_labels == []


@pytest.mark.parametrize(("given", "expected"), [
    ("semantic", SemanticConfig()),  # a bare name is short for {name: NAME}
    ({"name": "semantic", "seed": 3}, SemanticConfig(seed=3)),
    ({"name": "centernet", "runner": "auto-320"}, CenterNetConfig(runner="auto-320")),
    ({"name": "owlv2", "model_dir": "/x"}, Owlv2Config(model_dir="/x")),
])
def test_the_backend_is_chosen_by_name(given, expected) -> None:
    assert DetectParams.model_validate({"backend": given}).backend == expected


def test_params_keep_the_defaults_and_refuse_another_backends_keys() -> None:
    p = DetectParams()
    assert p.backend == CenterNetConfig() and (p.backend.runner, p.backend.threshold) == ("reference", 0.25)
    assert (Owlv2Config().threshold, SemanticConfig().threshold) == (0.1, 0.0)
    with pytest.raises(ValueError, match=r"backend\.semantic\.runner"):
        DetectParams.model_validate({"backend": {"name": "semantic", "runner": "auto-320"}})
    with pytest.raises(ValueError, match="backend"):
        DetectParams.model_validate({"backend": "yolo"})


@pytest.mark.parametrize(("cfg", "vocabulary"), [(CenterNetConfig(), "coco"), (SemanticConfig(), "categories"),
                                                 (Owlv2Config(), "open")])
def test_each_backend_names_its_vocabulary(cfg, vocabulary: str) -> None:
    assert cfg.vocabulary == vocabulary


def check(params: DetectParams, masks: bool = True, k: int = K) -> None:
    """The graph check of a detect stage against obs and detections channels of these shapes."""
    obs_arrays = [ArraySpec("rgb", "uint8", (H, W, 3)), ArraySpec("depth", "float32", (H, W)),
                  ArraySpec("pose", "float64", (4,))]
    if masks:
        obs_arrays += [ArraySpec("instance", "int32", (H, W)), ArraySpec("category", "int32", (H, W))]
    dets = MessageSpec((ArraySpec("boxes", "float32", (k, 4)), ArraySpec("scores", "float32", (K,)),
                        ArraySpec("masks", "bool", (K, H, W)), ArraySpec("depth", "float32", (H, W)),
                        ArraySpec("pose", "float64", (4,))))
    channels = {"obs": ("slot", MessageSpec(tuple(obs_arrays))), "detections": ("slot", dets)}
    check_ports(DetectStage, DetectStage.ports(params), {"obs": "obs"}, {"detections": "detections"}, channels, {})
    DetectStage.check(params)


def test_channel_shape_mismatch_is_refused() -> None:
    check(DetectParams(backend="semantic"))
    with pytest.raises(PortError, match=r"array scores is float32\[4\], expected float32\[K\]: does not match "
                                        r"\(K=5 from writes.detections boxes\)"):
        check(DetectParams(backend="semantic"), k=5)


def test_the_semantic_stand_in_needs_the_answer_key() -> None:
    check(DetectParams(backend="centernet"), masks=False)
    with pytest.raises(PortError, match="lacks array instance"):
        check(DetectParams(backend="semantic"), masks=False)


def test_missing_weights_are_refused_when_the_graph_is_checked(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.delenv("RTNAV_OWLV2_DIR", raising=False)
    with pytest.raises(ValueError, match="no weights folder"):
        DetectStage.check(DetectParams(backend="owlv2"))
    monkeypatch.setenv("RTNAV_CACHE", str(tmp_path))
    with pytest.raises(ValueError, match="CenterNet weights missing"):
        DetectStage.check(DetectParams(backend="centernet"))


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


def test_confirmed_synonyms_join_the_target_labels_and_the_queries() -> None:
    from types import SimpleNamespace

    fake = FakeCenterNet()
    s = DetectStage.__new__(DetectStage)
    s.detector, s.p, s.ctx = fake, DetectParams(backend="centernet"), SimpleNamespace(log=logging.getLogger("t"))
    s.applied = ()
    s._new_episode("sofa")
    s._add_synonyms(["bench", "couch", "not a coco label"])  # known labels only; couch is there already
    assert s.target_labels == ("couch", "bench") and fake.queries[-1] == ["couch", "bench"]
    s._add_synonyms(["bench", "couch", "not a coco label"])  # the same again: nothing to redo
    assert len(fake.queries) == 2
    s._new_episode("bed")  # a new episode starts from its own match
    assert s.target_labels == ("bed",) and fake.queries[-1] == ["bed"]


def test_queries_of_another_episode_are_ignored(caplog: pytest.LogCaptureFixture) -> None:
    s = stage(caplog)
    q = received({}, m.QueriesMeta(index=1, episode="1", labels=["chair"]))
    assert s.step({"obs": obs(0, "sofa"), "queries": q})["detections"].meta.target_labels == ["couch"]
    q = received({}, m.QueriesMeta(index=0, episode="0", labels=["chair"]))
    assert s.step({"obs": obs(0, "sofa"), "queries": q})["detections"].meta.target_labels == ["couch", "chair"]


def test_the_vocabulary_reaches_the_mappers_objects(caplog: pytest.LogCaptureFixture) -> None:
    from stages.mapping.stage import MapperParams, MapperStage

    mapper = MapperStage.for_test(MapperParams(), {"H": H, "W": W, "K": K, "S": 200, "F": 4}, meta_max=8192)
    frame = obs(0, "sofa")
    assert mapper.step({"obs": frame})["objects"].meta.vocabulary == ""  # no detections yet
    out = stage(caplog).step({"obs": frame})["detections"]
    objects = mapper.step({"obs": frame, "detections": received(out.arrays, out.meta, seq=1)})["objects"]
    assert objects.meta.vocabulary == "categories"
    assert mapper.step({"obs": obs(1, "bed")})["objects"].meta.vocabulary == "categories"  # kept: the detector's


def test_the_oracle_profile_swaps_the_detector_whole() -> None:
    from pathlib import Path

    from pipeline.graph import load_doc

    root = Path(__file__).parents[3] / "profiles"
    base = load_doc(root / "rtnav.yaml")["stages"]["detector"]["params"]["backend"]
    assert DetectParams.model_validate({"backend": base}).backend == CenterNetConfig(runner="auto-512")
    swapped = load_doc(root / "rtnav-oracle.yaml")["stages"]["detector"]["params"]["backend"]
    assert swapped == {"name": "semantic"}  # centernet's runner is not inherited
    assert DetectParams.model_validate({"backend": swapped}).backend == SemanticConfig()
