"""A fixed, seeded set of simulator renders for scoring detectors: every object of the six HM3D
goal categories in a few generated apartments, seen from navigable cells 1.2-3.5 m away, with the
truth (instance boxes and image coverage) from the renderer's masks."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stages.common.categories import CATEGORIES, CATEGORY_ID
from stages.detect.base import Detections, box_iou, boxes_of_instances
from stages.sim.assets.catalogue import Model
from stages.sim.kinematics import Pose
from stages.sim.render import FLAT, CameraConfig, Frame, Renderer, ShadingConfig
from stages.sim.scenegen import generate_scene
from stages.sim.scenes import navgrid_of

# HM3D goal category -> the simulator's category of the same objects.
GOAL_CATEGORIES = {"chair": "chair", "sofa": "couch", "bed": "bed", "toilet": "toilet", "tv_monitor": "tv",
                   "plant": "plant"}
SCENE_SEEDS = (101, 102, 103, 104, 105, 106, 107, 108)


@dataclass
class Truth:
    instance: int
    category: str  # the simulator's category name
    box: np.ndarray  # x1, y1, x2, y2
    coverage: float  # fraction of the image's pixels


@dataclass
class Sample:
    scene: str
    pose: Pose
    frame: Frame
    truth: list[Truth]


def truths_of(frame: Frame) -> list[Truth]:
    assert frame.instance is not None and frame.category is not None
    out = []
    size = frame.instance.size
    for inst, (x1, y1, x2, y2, n) in boxes_of_instances(frame.instance).items():
        cat = int(np.bincount(frame.category[frame.instance == inst]).argmax())
        if cat:
            out.append(Truth(inst, CATEGORIES[cat - 1], np.array([x1, y1, x2, y2], np.float32), float(n) / size))
    return out


def render_set(catalogue: list[Model], width: int = 320, height: int = 240, seeds: tuple[int, ...] = SCENE_SEEDS,
               views_per_object: int = 2, threads: int = 2, shading: ShadingConfig = FLAT) -> list[Sample]:
    """Renders where a goal-category object is the view's subject (others may be in view too). The
    views are chosen on the instance masks, which do not depend on `shading`: every shading gets the
    same poses."""
    rng = np.random.default_rng(0)
    cam = CameraConfig(width, height)
    wanted = {CATEGORY_ID[c] for c in GOAL_CATEGORIES.values()}
    samples = []
    for seed in seeds:
        scene = generate_scene(seed, catalogue)
        grid = navgrid_of(scene)
        renderer = Renderer(scene, cam, threads=threads, shading=shading)
        rows, cols = np.nonzero(grid.free)
        xs, zs = grid.centre(rows, cols)
        for obj in scene.objects:
            if CATEGORY_ID[obj.category] not in wanted:
                continue
            ox, _, oz = obj.position
            d = np.hypot(xs - ox, zs - oz)
            near = np.flatnonzero((d > 1.2) & (d < 3.5))
            got = 0
            for i in rng.permutation(near)[:12]:
                yaw = math.atan2(-(ox - xs[i]), -(oz - zs[i]))  # forward is (-sin yaw, -cos yaw)
                pose = Pose(float(xs[i]), float(zs[i]), yaw, 0.0)
                frame = renderer.render(pose, masks=True)
                if np.count_nonzero(frame.instance == obj.object_id) < 0.005 * frame.instance.size:
                    continue  # hidden behind something: not this object's view
                samples.append(Sample(scene.scene_id, pose, frame, truths_of(frame)))
                got += 1
                if got == views_per_object:
                    break
    return samples


@dataclass
class CategoryScore:
    true_pos: int = 0
    false_pos: int = 0
    truths: int = 0  # instances covering >= min_coverage

    @property
    def recall(self) -> float:
        return self.true_pos / self.truths if self.truths else float("nan")

    @property
    def precision(self) -> float:
        n = self.true_pos + self.false_pos
        return self.true_pos / n if n else float("nan")


def score(dets: Detections, truth: list[Truth], category: str, scores: CategoryScore, min_coverage: float = 0.02,
          iou: float = 0.5) -> None:
    """Greedy matching by score at IoU >= `iou`, one category. A detection of a truth smaller than
    `min_coverage` is neither a hit nor a false positive (COCO's 'ignore' rule)."""
    gts = [t for t in truth if t.category == category]
    big = [t.coverage >= min_coverage for t in gts]
    scores.truths += sum(big)
    d = dets.of({category})
    if len(d) == 0:
        return
    order = np.argsort(-d.scores)
    ious = box_iou(d.boxes[order], np.array([t.box for t in gts]).reshape(-1, 4))
    used = np.zeros(len(gts), bool)
    for k in range(len(order)):
        cand = np.flatnonzero(~used & (ious[k] >= iou)) if len(gts) else np.array([], int)
        if len(cand) == 0:
            scores.false_pos += 1
            continue
        counted = cand[np.asarray(big)[cand]]  # as COCO: match an object that counts before an ignored one
        pool = counted if len(counted) else cand
        j = int(pool[np.argmax(ious[k, pool])])
        used[j] = True
        if big[j]:
            scores.true_pos += 1
