"""The detector stage: reads `obs` (RGB-D + pose), writes `detections` at its own pace.

Each message carries the frame's depth and pose beside the boxes, so a consumer (the mapper) can
back-project the masks of exactly the frame that was detected on, however late it arrives. The
target of the episode (obs meta `category`) is matched to the backend's labels once per episode; a
target no label matches is logged and flagged (`target_labels` empty) rather than silently missed.
Labels the planner confirmed as synonyms of the target (optional `queries` port) join them.
With `after_action` (the synchronous baselines) it detects only the frames that open a loop: the
first one after the robot carried out the answer to the last frame detected (`gate.py`).

`backend` chooses the detector by name, with its own config beside the name (stages.detect.configs):
`backend: {name: centernet, runner: auto-512}` (`backend: semantic` is short for `{name: semantic}`).
Each message's meta names the backend's label set (`vocabulary`: coco, categories or open), so
the consumers take it from the detector instead of being told it by hand.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, Field

from pipeline.choice import Choice
from pipeline.errors import UserError
from pipeline.ports import Port
from pipeline.stage import Inputs, Out, Outputs, Stage, StageContext, StageParams
from stages.common import messages as m
from stages.detect.base import Detections, FrameInput
from stages.detect.configs import CenterNetConfig, Owlv2Config, SemanticConfig
from stages.detect.gate import AfterActionGate
from stages.detect.masks import detection_masks
from stages.detect.vocab import default_embedder, match_labels, phrases

DetectorChoice = Choice(CenterNetConfig, Owlv2Config, SemanticConfig)


class DetectParams(StageParams):
    backend: DetectorChoice = Field(default_factory=CenterNetConfig)
    match_threshold: float = Field(default=0.6, ge=0, le=1)
    masks: bool = True  # box-prompted depth masks (the MobileSAM stand-in); false: the whole box
    # the synchronous agent's loop: detect a frame only once the action answering the last one is done
    after_action: bool = False
    # after_action: a loop lost this long is given up (longer than a blocking planner waits: 4 x (8 + 2) s)
    reopen_s: float | None = Field(default=60.0, gt=0)


class DetectStage(Stage):
    Params = DetectParams

    reads = {"obs": m.OBS, "queries": m.QUERIES.optional()}
    writes = {"detections": m.DETECTIONS}

    @classmethod
    def ports(cls, params: BaseModel) -> tuple[dict[str, Port], dict[str, Port]]:
        if params.backend.reads_masks:  # the stand-in reads the answer key
            return {**cls.reads, "obs": m.OBS.requiring("masks")}, cls.writes
        return cls.reads, cls.writes

    @classmethod
    def check(cls, params: BaseModel) -> None:
        try:  # refuse missing weights before anything starts
            params.backend.check()
        except UserError as exc:
            raise ValueError(str(exc)) from None

    def setup(self, ctx: StageContext) -> None:
        self.p: DetectParams = ctx.params
        self.capacity = ctx.dims["K"]
        self.detector = self.p.backend.build(ctx.threads)
        if not self.open_set:  # the label matcher's model loads now, not on the clock
            default_embedder()(list(self.detector.vocabulary))
        if isinstance(self.p.backend, CenterNetConfig):  # the first run of a graph costs seconds: not on the clock
            ctx.log.info("centernet runner %s (asked for %s)", self.detector.runner, self.p.backend.runner)
            self.detector.detect(FrameInput(np.zeros((ctx.dims["H"], ctx.dims["W"], 3), np.uint8)))
        self.episode: int | None = None
        self.target_labels: tuple[str, ...] = ()
        self.own_labels: tuple[str, ...] = ()  # the episode's match of the name, before any synonyms
        self.category = ""
        self.applied: tuple[str, ...] = ()  # the synonyms last received
        self.stamps: list[int] = []  # write times of the frames detected on, this episode
        self.gate = AfterActionGate(self.p.reopen_s) if self.p.after_action else None

    @property
    def open_set(self) -> bool:
        """An open-vocabulary backend: its labels are the queries it is given."""
        return self.p.backend.vocabulary == "open"

    def _new_episode(self, category: str) -> None:
        self.category, self.applied = category, ()
        if self.open_set:
            self.detector.set_queries(phrases(category))
            self.target_labels = self.own_labels = self.detector.vocabulary
            return
        match = match_labels(category, self.detector.vocabulary, threshold=self.p.match_threshold)
        self.target_labels = self.own_labels = match.labels
        # a closed set: centernet reads the target's heatmap channels at their own thresholds (others ignore it)
        self.detector.set_queries(list(match.labels))
        if not match.matched:
            sim = match.similarity
            best = max(sim, key=sim.get) if sim else None
            self.ctx.log.warning("target %r matches no label of detector %s (closest: %r at %.2f)", category,
                                 self.detector.name, best, sim.get(best, 0.0) if best else 0.0)

    def step(self, inputs: Inputs) -> Outputs | None:
        obs = inputs["obs"]
        if obs is None or obs.meta.done:
            return None
        meta: m.ObsMeta = obs.meta
        if self.gate is not None and not self.gate.take(meta, self.ctx.now_ns() / 1e9):
            return None  # the loop is still thinking, or its action still running: not a frame of its own
        if meta.index != self.episode:
            self._report()
            self.episode = meta.index
            self._new_episode(meta.category)
        q = inputs.get("queries")
        if q is not None and q.meta.index == meta.index:
            self._add_synonyms(q.meta.labels)
        self.stamps.append(obs.write_ns)
        a = obs.arrays
        frame = FrameInput(np.asarray(a["rgb"]), np.asarray(a["depth"]), a.get("instance"), a.get("category"),
                           key=(meta.episode, obs.frame_id))
        det = self.detector.detect(frame)
        det = det.select(np.argsort(-det.scores)[: self.capacity])
        arrays = self.pack(det, frame, np.asarray(a["pose"], np.float64), meta.camera)
        out = m.DetectionsMeta(n=len(det), labels=list(det.labels), index=meta.index, episode=meta.episode,
                               category=meta.category, target_labels=list(self.target_labels), camera=meta.camera,
                               vocabulary=self.p.backend.vocabulary)
        return {"detections": Out(arrays, out)}

    def _add_synonyms(self, labels: list[str]) -> None:
        """The planner's confirmed synonyms join the target's labels (and the query readout)."""
        if tuple(labels) == self.applied:
            return
        self.applied = tuple(labels)
        known = None if self.open_set else set(self.detector.vocabulary)
        extra = tuple(lab for lab in labels if (known is None or lab in known) and lab not in self.own_labels)
        self.target_labels = self.own_labels + extra
        if self.open_set:
            self.detector.set_queries(list(dict.fromkeys([*phrases(self.category), *extra])))
            self.target_labels = self.detector.vocabulary
        else:
            self.detector.set_queries(list(self.target_labels))
        if extra:
            self.ctx.log.info("target %r: synonyms %s join its labels", self.category, list(extra))

    def pack(self, det: Detections, frame: FrameInput, pose: np.ndarray,
             camera: m.CameraMeta) -> dict[str, np.ndarray]:
        assert frame.depth is not None
        k = self.capacity
        h, w = frame.depth.shape
        boxes = np.zeros((k, 4), np.float32)
        scores = np.zeros(k, np.float32)
        masks = np.zeros((k, h, w), bool)
        n = len(det)
        boxes[:n], scores[:n] = det.boxes, det.scores
        masks[:n] = detection_masks(frame.depth, det.boxes, camera.hfov_deg, camera.height, float(pose[3]),
                                    camera.max_depth, derive=self.p.masks)
        return {"boxes": boxes, "scores": scores, "masks": masks, "depth": frame.depth,  # copied once, by publishing
                "pose": pose}

    def _report(self) -> None:
        """The episode's detection figures: unique frames per second and the blind gap p95."""
        if self.episode is None or len(self.stamps) < 2:
            self.stamps = []
            return
        t = np.asarray(self.stamps, np.float64) / 1e9
        gaps_ms = np.diff(t) * 1e3
        self.ctx.write_record("episodes", self.episode, {
            "detection_fps": round((len(t) - 1) / (t[-1] - t[0]), 3) if t[-1] > t[0] else None,
            "detector_frames": len(t), "detector_blind_gap_p95_ms": round(float(np.percentile(gaps_ms, 95)), 1),
            **({"detector_loops_lost": self.gate.reopened} if self.gate is not None else {})})
        self.stamps = []
        if self.gate is not None:
            self.gate.reopened = 0

    def teardown(self) -> None:
        self._report()
        self.detector = None  # type: ignore[assignment]

