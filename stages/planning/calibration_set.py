"""The verifiers' calibration set: the candidates the agent's own perception proposes on `val`
scenes (never `val_mini`, never the reported `test`), each labelled by the simulator's truth.

Per scene, the robot looks around (12 headings, 30 deg apart, as the agent's spin) from the starts
of the scene's `val` episodes and from navigable cells drawn with a seeded generator; each lit
320x240 frame is detected once (the graph's CenterNet runner: one run of the network gives the
heatmap) and, per target category, read as the agent reads it when that category is the episode's
target (`merge_readouts` of the top-k and the query readout at the target labels' channels, as
`set_queries` does); each category's detections are folded into that category's own object graph
(`stages.mapping.fold`, the mapper's code and config). A candidate is a confirmed, not blacklisted
object of the target's labels with a goal point (`MapObject`'s rule for a verify question); it is the
target when its centroid lies within the half diagonal + 0.3 m of a true object of the category (the
oracle stand-in's radius, per object). What it really is otherwise: the category of the scene object
whose radius holds it, or `nothing` (a wall, a cabinet: objects of no goal category).

Differences from the agent's runs, said: views come from spins at fixed places, not from a path
(no approach: fewer close views); the best view is the only picture kept per object (as the mapper
ships); synonyms are off (as in `profiles/rtnav.yaml`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from stages.common.messages import CameraMeta
from stages.common.robot import Pose
from stages.detect.base import FrameInput
from stages.detect.centernet import COCO_LABELS, CenterNetDetector, merge_readouts, query_readout, query_thresholds
from stages.detect.masks import detection_masks
from stages.detect.vocab import match_labels
from stages.mapping.fold import fold_detections
from stages.mapping.object_graph import GraphConfig, ObjectGraph
from stages.sim.assets.catalogue import Model
from stages.sim.episodes import Episode
from stages.sim.render import LIT, CameraConfig, Renderer
from stages.sim.scene import Scene, SceneObject
from stages.sim.scenes import load_scene, navgrid_of

CATEGORIES = ("chair", "couch", "bed", "toilet", "tv", "plant")
HEADINGS = 12
CONTEXT_RADIUS_M = 2.0  # objects this near are named in a question (PolicyConfig.context_radius_m)
MAX_POINTS = 3000  # per detection mask (MapperParams.max_points)


@dataclass
class Candidate:
    """One object the planner would ask a verifier about, and the truth about it."""

    scene: str
    category: str  # the episode's target
    label: str  # the object graph's label for it
    score: float  # its best detector score for that label
    n_views: int
    centroid: tuple[float, float, float]
    goal: tuple[float, float]
    distance_m: float  # from the camera of its best view to its goal point
    box: tuple[float, float, float, float]  # in the best view
    frame: int  # the best view's row in the set's frames
    other_labels: list[str] = field(default_factory=list)
    nearby: list[str] = field(default_factory=list)  # labels of other objects within CONTEXT_RADIUS_M
    truth: bool = False
    really: str = "nothing"
    goal_objects: list[tuple[float, float]] = field(default_factory=list)  # the category's true centres
    goal_radius_m: float = 0.5  # the oracle's radius for this scene and category (the largest)


def radius_of(o: SceneObject) -> float:
    """A candidate this near an object's centre is that object (the oracle's rule, per object)."""
    return math.hypot(o.size[0], o.size[2]) / 2 + 0.3


def what_is_there(scene: Scene, x: float, z: float) -> SceneObject | None:
    """The nearest scene object whose radius holds (x, z)."""
    best, best_d = None, math.inf
    for o in scene.objects:
        d = math.hypot(o.position[0] - x, o.position[2] - z)
        if d <= radius_of(o) and d < best_d:
            best, best_d = o, d
    return best


def look_poses(scene: Scene, episodes: list[Episode], starts: int, wander: int, seed: int) -> list[Pose]:
    """12 headings at each of the first `starts` distinct episode starts and at `wander` navigable cells."""
    places = []
    for e in episodes:
        p = (round(e.start_position[0], 2), round(e.start_position[2], 2))
        if p not in places:
            places.append(p)
    places = places[:starts]
    grid = navgrid_of(scene)
    rows, cols = np.nonzero(grid.free)
    rng = np.random.default_rng([seed, sum(map(ord, scene.scene_id))])
    for i in rng.choice(len(rows), size=min(wander, len(rows)), replace=False):
        places.append(tuple(float(v) for v in grid.centre(int(rows[i]), int(cols[i]))))
    return [Pose(x, z, k * 2 * math.pi / HEADINGS, 0.0) for x, z in places for k in range(HEADINGS)]


def target_labels(category: str) -> tuple[str, ...]:
    """The detector's labels for a target, matched as the detect stage matches them."""
    return match_labels(category, COCO_LABELS).labels


def scene_candidates(scene: Scene, episodes: list[Episode], detector: CenterNetDetector, camera: CameraConfig,
                     frames: list[np.ndarray], starts: int = 4, wander: int = 12, seed: int = 0,
                     categories: tuple[str, ...] = CATEGORIES) -> list[Candidate]:
    """The scene's candidates for each category; their best views are appended to `frames`."""
    renderer = Renderer(scene, camera, threads=1, shading=LIT)
    cam = CameraMeta(hfov_deg=camera.hfov_deg, height=camera.camera_height, min_depth=camera.min_depth,
                     max_depth=camera.max_depth, floor_y=scene.floor_y)
    labels = {c: target_labels(c) for c in categories}
    graphs = {c: ObjectGraph(GraphConfig(max_depth=cam.max_depth, camera_height=cam.height)) for c in categories}
    kept: dict[int, np.ndarray] = {}
    poses: dict[int, np.ndarray] = {}
    for fid, pose in enumerate(look_poses(scene, episodes, starts, wander, seed)):
        frame = renderer.render(pose, masks=False)
        p = np.array([pose.x, pose.z, pose.yaw, pose.pitch])
        kept[fid], poses[fid] = frame.rgb, p
        heads = detector.heads(FrameInput(frame.rgb))
        topk = detector.topk(heads)
        for c in categories:
            q = set(labels[c])
            det = merge_readouts(topk, query_readout(heads, query_thresholds(labels[c], detector.runner)), q)
            det = det.select(np.argsort(-det.scores, kind="stable")[:16])  # the detections channel's K
            masks = detection_masks(frame.depth, det.boxes, cam.hfov_deg, cam.height, 0.0, cam.max_depth)
            fold_detections(graphs[c], det.labels, det.scores, det.boxes, masks, frame.depth, p, cam, fid,
                            MAX_POINTS, lambda i, fid=fid: np.random.default_rng([seed, fid, i]))
    out = []
    for c in categories:
        goals = [o for o in scene.objects if o.category == c]
        radius = max((radius_of(o) for o in goals), default=0.5)
        objs = graphs[c].to_message()
        for o in objs:
            bv = o["best_view"]
            if o["label"] not in labels[c] or not o["confirmed"] or o["blacklisted"] or bv is None:
                continue
            cam_xz = poses[bv["frame_id"]][:2]
            goal = graphs[c].goal_point(o["id"], cam_xz)
            if goal is None:
                continue
            x, _, z = o["centroid"]
            there = what_is_there(scene, x, z)
            truth = any(math.hypot(g.position[0] - x, g.position[2] - z) <= radius_of(g) for g in goals)
            nearby = sorted({n["label"] for n in objs if n["id"] != o["id"]
                             and math.hypot(n["centroid"][0] - x, n["centroid"][2] - z) < CONTEXT_RADIUS_M})
            frames.append(kept[bv["frame_id"]])
            out.append(Candidate(
                scene.scene_id, c, o["label"], float(o["score"]), int(o["n_views"]), tuple(o["centroid"]),
                (float(goal[0]), float(goal[1])), round(math.hypot(goal[0] - cam_xz[0], goal[1] - cam_xz[1]), 2),
                tuple(bv["box"]), len(frames) - 1, list(o["other_labels"]), nearby, truth,
                c if truth else (there.category if there is not None else "nothing"),
                [(g.position[0], g.position[2]) for g in goals], round(radius, 3)))
    return out


def build_set(episodes: list[Episode], catalogue: list[Model], out_dir: Path, runner: str = "auto-512",
              scenes: int | None = None, starts: int = 4, wander: int = 12, seed: int = 0,
              progress: Callable[[str], None] | None = None) -> list[Candidate]:
    """Build the set over the episodes' scenes (the first `scenes` of them, sorted) and write
    `candidates.jsonl`, `frames.npz` (the best views, uint8) and `set.json` (how it was made)."""
    by_scene: dict[str, list[Episode]] = {}
    for e in episodes:
        by_scene.setdefault(e.scene_id, []).append(e)
    ids = sorted(by_scene)[:scenes]
    detector = CenterNetDetector(runner=runner, threads=1)
    camera = CameraConfig(320, 240)
    frames: list[np.ndarray] = []
    cands: list[Candidate] = []
    for sid in ids:
        if progress is not None:
            progress(sid)
        cands += scene_candidates(load_scene(sid, catalogue), by_scene[sid], detector, camera, frames,
                                  starts, wander, seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "scores.json").unlink(missing_ok=True)  # scores of another set
    tmp = out_dir / "frames.tmp.npz"
    np.savez_compressed(tmp, frames=np.stack(frames) if frames else np.zeros((0, 240, 320, 3), np.uint8))
    tmp.replace(out_dir / "frames.npz")
    (out_dir / "candidates.jsonl").write_text("".join(json.dumps(asdict(c)) + "\n" for c in cands))
    (out_dir / "set.json").write_text(json.dumps({
        "scenes": ids, "runner": detector.runner, "starts": starts, "wander": wander, "seed": seed,
        "headings": HEADINGS, "camera": [camera.width, camera.height, camera.hfov_deg], "candidates": len(cands),
    }, indent=1) + "\n")
    return cands


def read_set(out_dir: Path) -> tuple[list[Candidate], np.ndarray | None, dict]:
    """The set written by `build_set`: candidates, best-view frames (None for a set kept without
    them, as under docs/results: its cached scores need none), how it was made."""
    cands = []
    for ln in (out_dir / "candidates.jsonl").read_text().splitlines():
        d = json.loads(ln)
        for k in ("centroid", "goal", "box"):
            d[k] = tuple(d[k])
        d["goal_objects"] = [tuple(g) for g in d["goal_objects"]]
        cands.append(Candidate(**d))
    frames = None
    if (out_dir / "frames.npz").exists():
        with np.load(out_dir / "frames.npz") as z:
            frames = z["frames"]
    return cands, frames, json.loads((out_dir / "set.json").read_text())
