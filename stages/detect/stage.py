"""The detector stage: reads `obs` (RGB-D + pose), writes `detections` at its own pace.

Each message carries the frame's depth and pose beside the boxes, so a consumer (the mapper) can
back-project the masks of exactly the frame that was detected on, however late it arrives. The
target of the episode (obs meta `category`) is matched to the backend's labels once per episode; a
target no label matches is logged and flagged (`target_labels` empty) rather than silently missed.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pipeline.errors import UserError
from pipeline.stage import Inputs, Out, Outputs, Stage, StageContext
from shm import MessageSpec
from stages.detect.assets import centernet_model_json
from stages.detect.base import Detections, Detector, FrameInput
from stages.detect.masks import box_mask, floor_pixels
from stages.detect.semantic import SemanticParams
from stages.detect.vocab import default_embedder, match_labels, phrases


class DetectParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    backend: Literal["centernet", "owlv2", "semantic"] = "centernet"
    threshold: float | None = Field(default=None, ge=0, le=1)  # None: the backend's own
    owlv2_dir: str | None = None
    semantic: SemanticParams = SemanticParams()
    match_threshold: float = Field(default=0.6, ge=0, le=1)
    masks: bool = True  # box-prompted depth masks (the MobileSAM stand-in); false: the whole box


def make_detector(p: DetectParams, threads: int = 1) -> Detector:
    if p.backend == "centernet":
        from stages.detect.centernet import CenterNetDetector

        det: Detector = CenterNetDetector(threads=threads)
    elif p.backend == "owlv2":
        from stages.detect.owlv2 import Owlv2Detector

        det = Owlv2Detector(p.owlv2_dir)
    else:
        from stages.detect.semantic import SemanticDetector

        det = SemanticDetector(p.semantic)
    if p.threshold is not None:
        det.threshold = p.threshold
    return det


def detections_spec_check(spec: MessageSpec, frame_shape: tuple[int, int] | None = None) -> int:
    """The channel's capacity (max detections per frame); ValueError if its arrays are wrong."""
    arrays = {a.name: a for a in spec.arrays}
    need = {"boxes": "<f4", "scores": "<f4", "masks": "|b1", "depth": "<f4", "pose": "<f8"}
    bad = [n for n, dt in need.items() if n not in arrays or arrays[n].dtype != dt]
    if bad:
        raise ValueError(f"channel 'detections' needs boxes f4[K,4], scores f4[K], masks bool[K,H,W], depth f4[H,W], "
                         f"pose f8[4]; wrong or missing: {bad}")
    k = arrays["boxes"].shape[0]
    if arrays["boxes"].shape != (k, 4) or arrays["scores"].shape != (k,) or arrays["masks"].shape[0] != k:
        raise ValueError("channel 'detections': boxes, scores and masks must agree on K")
    if frame_shape is not None and (arrays["masks"].shape[1:] != frame_shape or arrays["depth"].shape != frame_shape):
        raise ValueError(f"channel 'detections': masks and depth must be {list(frame_shape)} like obs depth")
    return k


class DetectStage(Stage):
    Params = DetectParams

    @classmethod
    def check_channels(cls, reads: dict[str, MessageSpec], writes: dict[str, MessageSpec], params: BaseModel) -> None:
        if "obs" not in reads or "detections" not in writes:
            raise ValueError("DetectStage reads obs and writes detections")
        obs = {a.name: a for a in reads["obs"].arrays}
        if not {"rgb", "depth", "pose"} <= set(obs):
            raise ValueError("DetectStage: channel 'obs' must hold rgb, depth and pose")
        detections_spec_check(writes["detections"], obs["depth"].shape)
        if params.backend == "semantic" and "instance" not in obs:
            raise ValueError("DetectStage: backend 'semantic' needs obs instance and category masks")
        try:  # refuse missing weights before anything starts
            if params.backend == "owlv2":
                from stages.detect.owlv2 import model_dir

                model_dir(params.owlv2_dir)
            elif params.backend == "centernet":
                centernet_model_json()
        except UserError as exc:
            raise ValueError(str(exc)) from None

    def setup(self, ctx: StageContext) -> None:
        super().setup(ctx)
        self.p: DetectParams = ctx.params
        self.capacity = detections_spec_check(ctx.writes["detections"])
        self.detector = make_detector(self.p, ctx.threads)
        if self.detector.name != "owlv2":  # the label matcher's model loads now, not on the clock
            default_embedder()(list(self.detector.vocabulary))
        obs = {a.name: a.shape for a in ctx.reads["obs"].arrays}
        if self.detector.name == "centernet":  # the first run of a graph costs seconds: not on the clock
            self.detector.detect(FrameInput(np.zeros(obs["rgb"], np.uint8)))
        self.episode: int | None = None
        self.target_labels: tuple[str, ...] = ()

    def _new_episode(self, category: str) -> None:
        if self.detector.name == "owlv2":
            self.detector.set_queries(phrases(category))
            self.target_labels = self.detector.vocabulary
            return
        m = match_labels(category, self.detector.vocabulary, threshold=self.p.match_threshold)
        self.target_labels = m.labels
        if self.detector.name == "centernet":  # read the target's heatmap channels at their own thresholds
            self.detector.set_queries(list(m.labels))
        if not m.matched:
            best = max(m.similarity, key=m.similarity.get) if m.similarity else None
            self.ctx.log.warning("target %r matches no label of detector %s (closest: %r at %.2f)", category,
                                 self.detector.name, best, m.similarity.get(best, 0.0) if best else 0.0)

    def step(self, inputs: Inputs) -> Outputs | None:
        obs = inputs.get("obs")
        if obs is None or obs.meta.get("done"):
            return None
        if obs.meta["index"] != self.episode:
            self.episode = obs.meta["index"]
            self._new_episode(obs.meta["category"])
        a = obs.arrays
        frame = FrameInput(np.asarray(a["rgb"]), np.asarray(a["depth"]), a.get("instance"), a.get("category"))
        det = self.detector.detect(frame)
        det = det.select(np.argsort(-det.scores)[: self.capacity])
        arrays = self.pack(det, frame, np.asarray(a["pose"], np.float64), obs.meta.get("camera", {}))
        return {"detections": Out(arrays, self.meta(det, obs.meta))}

    def pack(self, det: Detections, frame: FrameInput, pose: np.ndarray, camera: dict) -> dict[str, np.ndarray]:
        assert frame.depth is not None
        k = self.capacity
        h, w = frame.depth.shape
        boxes = np.zeros((k, 4), np.float32)
        scores = np.zeros(k, np.float32)
        masks = np.zeros((k, h, w), bool)
        n = len(det)
        boxes[:n], scores[:n] = det.boxes, det.scores
        if self.p.masks and n:
            floor = floor_pixels(frame.depth, camera["hfov_deg"], camera["height"], float(pose[3])) \
                if camera else None
            for i in range(n):
                # near-clip pixels stay in (measured: excluding them lowers the IoU, 0.74 -> 0.73);
                # back-projection drops them anyway
                masks[i] = box_mask(frame.depth, det.boxes[i], max_depth=camera.get("max_depth"), floor=floor)
        else:
            for i in range(n):
                x1, y1, x2, y2 = (round(float(v)) for v in det.boxes[i])
                masks[i, max(0, y1):max(0, y2), max(0, x1):max(0, x2)] = True
        return {"boxes": boxes, "scores": scores, "masks": masks, "depth": frame.depth,  # copied once, by publishing
                "pose": pose}

    def meta(self, det: Detections, obs_meta: dict) -> dict:
        return {"n": len(det), "labels": det.labels, "index": obs_meta["index"], "episode": obs_meta["episode"],
                "category": obs_meta["category"], "target_labels": list(self.target_labels),
                "camera": obs_meta.get("camera", {})}

    def teardown(self) -> None:
        self.detector = None  # type: ignore[assignment]

