"""`semantic`: a STAND-IN detector for ablations, never the default.

It reads the simulator's instance and category masks (the answer key) and degrades them with a
seeded noise model (its config: stages.detect.configs.SemanticConfig), so a run can separate
"perception is wrong" from "the agent is wrong":
- misses: an object is found with a probability that rises with its pixel area and falls with
  its distance (p = p_max * area / (area + area50) * exp(-max(0, d - d0) / d_scale));
- label confusions: with probability `confusion` the label is replaced by another category;
- box jitter: each edge moves by a normal offset of `jitter` x the box size;
- false positives: Poisson(`false_positives`) random boxes with random labels per frame.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.errors import UserError
from pipeline.latency import keyed_rng
from stages.common.categories import CATEGORIES
from stages.detect.base import Detections, FrameInput, boxes_of_instances
from stages.detect.configs import SemanticConfig


class SemanticDetector:
    name = "semantic"

    def __init__(self, cfg: SemanticConfig | None = None) -> None:
        self.cfg = cfg or SemanticConfig()

    @property
    def threshold(self) -> float:
        return self.cfg.threshold

    @property
    def vocabulary(self) -> tuple[str, ...]:
        return CATEGORIES

    def set_queries(self, queries: list[str]) -> None:
        """Closed set: queries are matched to labels by the caller."""

    def detect(self, frame: FrameInput) -> Detections:
        if frame.instance is None or frame.category is None:
            raise UserError("detector 'semantic' needs the simulator's masks: give the obs channel "
                            "instance and category arrays")
        p = self.cfg
        # keyed by the frame (episode, frame id): a frame's noise does not depend on what came before it
        rng = keyed_rng(p.seed, "semantic", *frame.key)
        h, w = frame.instance.shape
        boxes, scores, labels = [], [], []
        for inst, (x1, y1, x2, y2, n) in boxes_of_instances(frame.instance).items():
            if n < p.min_pixels:
                continue
            where = frame.instance == inst
            cat = int(np.bincount(frame.category[where]).argmax())
            if cat == 0:
                continue
            dist = float(np.median(frame.depth[where])) if frame.depth is not None else 0.0
            prob = p.p_max * n / (n + p.area50) * math.exp(-max(0.0, dist - p.d0) / p.d_scale)
            if rng.random() >= prob:
                continue
            label = CATEGORIES[cat - 1]
            if rng.random() < p.confusion:
                label = CATEGORIES[int(rng.integers(len(CATEGORIES)))]
            bw, bh = x2 - x1, y2 - y1
            jit = rng.normal(0.0, p.jitter, 4) * np.array([bw, bh, bw, bh])
            box = np.clip(np.array([x1, y1, x2, y2]) + jit, 0, [w, h, w, h])
            if box[2] - box[0] < 1 or box[3] - box[1] < 1:
                continue
            boxes.append(box)
            scores.append(float(np.clip(prob + rng.normal(0, 0.05), 0.05, 1.0)))
            labels.append(label)
        for _ in range(rng.poisson(p.false_positives)):
            cx, cy = rng.uniform(0, w), rng.uniform(0, h)
            bw, bh = rng.uniform(0.05, 0.3) * w, rng.uniform(0.05, 0.3) * h
            boxes.append(np.clip([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], 0, [w, h, w, h]))
            scores.append(float(rng.uniform(0.05, 0.6)))
            labels.append(CATEGORIES[int(rng.integers(len(CATEGORIES)))])
        det = Detections(np.array(boxes).reshape(-1, 4), np.array(scores), labels)
        return det.select(det.scores >= self.threshold)
