"""Objects seen so far, as voxel sets fused over detections (RTNav object graph, VLFM point-cloud rules).

Rules, with their parameters in `GraphConfig`:
- A detection is the world points of its mask. One whose closest point is under 1 m from the camera
  is dropped (too near to trust, VLFM). One whose median depth along the optical axis is beyond
  0.95 x max depth, or that the caller flags (its box touches the image edge), is provisional: it
  adds points and votes, but its points are only used for the goal when the object has no others,
  and it does not count as a view.
- Points are kept per 0.1 m voxel (count and sum, so a voxel's point is the mean of its points).
- Merging: a detection joins the existing object of the same label whose voxels it shares (any
  voxel in common, i.e. 3D IoU > 0) or whose centroid is within 0.5 m; an object of another label
  takes it only when they overlap strongly (shared voxels >= half of the smaller set). Among
  candidates the most shared voxels, then the nearest centroid, wins. After a merge, objects that
  now satisfy the same rule with the grown object are merged into it too (the lower id survives,
  and lists the ids it absorbed, `merged_ids`, so a reader holding a vanished id can follow it).
- Labels: each detection votes its label with its score; an object's label is the argmax of the
  summed votes (ties: the higher best score); its score is the best score seen for that label.
- Views: a firm detection counts as a new view when its frame id is new and its camera pose differs
  from every counted view's by more than 0.1 m or 2.9 deg (yaw or pitch; the paper's reference code:
  0.1 m or 0.05 rad). Confirmed = 3 views. (Until fe9c45d: 0.25 m or 15 deg, which let a robot glance
  at the target from a door, a few frames from one place, and move on with it unconfirmed.)
- Best view: the detection with a box that saw the object best: a firm one beats a provisional one,
  then the higher score, then the later frame. Its frame id and box (what the VLM is shown) survive
  merges (the better of the two objects' best views is kept).
- Rejections: `reject(id, confidence)` counts those with confidence >= 0.6; at 3 the object is
  blacklisted for good: it still absorbs detections (so they do not spawn a twin) but is never
  confirmed or given a goal again, and an object merged with it inherits the blacklist.
- Goal: the closest voxel point (in x, z) to the agent of the largest DBSCAN cluster (eps 0.2 m,
  100 points, VLFM) of the points that detections of the object's own label brought. An object of
  another label merged in (a plant whose box masks bled onto the bed beside it) adds its votes and
  points, but not its place: the bed's goal is on the bed. DBSCAN runs on the voxel points weighted
  by their point counts (min_samples counts weights), which is close to clustering the raw points
  and far cheaper. If DBSCAN finds only noise, all the label's points are used. The object's core is
  the mean of that cluster's voxel points: where the object itself is (the goal is its edge nearest
  the robot, which at a TV on a cabinet is the cabinet's front).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sklearn.cluster import DBSCAN

from stages.mapping.projection import camera_rotation

_OFF = 1 << 20
_MASK = (1 << 21) - 1


@dataclass(frozen=True)
class GraphConfig:
    voxel_size: float = 0.1
    merge_distance: float = 0.5  # same label: centroids closer than this merge
    cross_label_overlap: float = 0.5  # other label: shared voxels / smaller set at least this
    min_views: int = 3
    view_min_translation: float = 0.1  # the paper's reference: 0.1 m or 0.05 rad
    view_min_rotation_deg: float = 2.9
    reject_confidence: float = 0.6
    max_rejections: int = 3
    min_distance: float = 1.0
    max_depth: float = 5.0
    far_fraction: float = 0.95
    camera_height: float = 0.88
    dbscan_eps: float = 0.2
    dbscan_min_points: int = 100


@dataclass(eq=False)
class VoxelSet:
    """Points binned per voxel; treated as immutable (merging makes a new set), so derived values are cached."""

    codes: np.ndarray  # (M,) int64, sorted, unique voxel keys
    counts: np.ndarray  # (M,) points in each voxel
    firm: np.ndarray  # (M,) of which from non-provisional detections
    sums: np.ndarray  # (M, 3) sum of the points

    @classmethod
    def from_points(cls, points: np.ndarray, voxel_size: float, firm: bool) -> VoxelSet:
        idx = np.floor(points / voxel_size).astype(np.int64) + _OFF
        codes = (idx[:, 0] << 42) | (idx[:, 1] << 21) | idx[:, 2]
        uniq, inv = np.unique(codes, return_inverse=True)
        counts = np.bincount(inv, minlength=len(uniq))
        sums = np.stack([np.bincount(inv, weights=points[:, d], minlength=len(uniq)) for d in range(3)], axis=1)
        return cls(uniq, counts, counts.copy() if firm else np.zeros_like(counts), sums)

    def merged(self, other: VoxelSet) -> VoxelSet:
        codes = np.concatenate([self.codes, other.codes])
        uniq, inv = np.unique(codes, return_inverse=True)
        n = len(uniq)
        counts = np.bincount(inv, weights=np.concatenate([self.counts, other.counts]), minlength=n).astype(np.int64)
        firm = np.bincount(inv, weights=np.concatenate([self.firm, other.firm]), minlength=n).astype(np.int64)
        both = np.concatenate([self.sums, other.sums])
        sums = np.stack([np.bincount(inv, weights=both[:, d], minlength=n) for d in range(3)], axis=1)
        return VoxelSet(uniq, counts, firm, sums)

    def overlap(self, other: VoxelSet) -> int:
        return int(np.intersect1d(self.codes, other.codes, assume_unique=True).size)

    def __len__(self) -> int:
        return len(self.codes)

    @property
    def points(self) -> np.ndarray:
        """(M, 3) mean point of each voxel."""
        return self.sums / self.counts[:, None]

    @functools.cached_property
    def centroid(self) -> np.ndarray:
        return self.sums.sum(axis=0) / self.counts.sum()

    @functools.cached_property
    def index_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Min and max voxel indices (x, y, z)."""
        idx = np.stack([self.codes >> 42, (self.codes >> 21) & _MASK, self.codes & _MASK], axis=1)
        return idx.min(axis=0), idx.max(axis=0)


@dataclass(frozen=True)
class View:
    frame_id: int
    x: float
    z: float
    yaw: float
    pitch: float


@dataclass(frozen=True)
class BestSeen:
    """The detection an object was best seen in: its frame, its box (x1, y1, x2, y2 pixels), its score."""

    frame_id: int
    box: tuple[float, float, float, float]
    score: float
    firm: bool

    def key(self) -> tuple[bool, float, int]:
        return self.firm, self.score, self.frame_id


def _better(a: BestSeen | None, b: BestSeen | None) -> BestSeen | None:
    if a is None or b is None:
        return a or b
    return b if b.key() > a.key() else a


@dataclass
class GraphObject:
    id: int
    voxels: VoxelSet
    votes: dict[str, float] = field(default_factory=dict)
    best_scores: dict[str, float] = field(default_factory=dict)
    views: list[View] = field(default_factory=list)
    n_detections: int = 0
    rejections: int = 0
    blacklisted: bool = False
    confirmed: bool = False
    last_frame: int = -1
    best: BestSeen | None = None  # the detection it was best seen in (boxes given to add_detection only)
    merged_ids: list[int] = field(default_factory=list)  # the objects merged into it (and into those), ascending ids
    # the voxels each label's detections brought (their union is `voxels`): the goal is the label's own
    label_voxels: dict[str, VoxelSet] = field(default_factory=dict, repr=False)
    # cached (label, voxel points of the goal cluster): a new detection or a relabelling makes it stale
    _goal_cluster: tuple[str, np.ndarray] | None = field(default=None, repr=False)

    @property
    def label(self) -> str:
        return max(self.votes, key=lambda k: (self.votes[k], self.best_scores.get(k, 0.0)))

    @property
    def score(self) -> float:
        return self.best_scores[self.label]

    @property
    def centroid(self) -> np.ndarray:
        return self.voxels.centroid

    @property
    def other_labels(self) -> list[str]:
        """The labels detections voted for it besides its own, most votes first."""
        own = self.label
        return [k for k in sorted(self.votes, key=lambda k: -self.votes[k]) if k != own]

    @property
    def n_views(self) -> int:
        return len(self.views)

    @property
    def provisional(self) -> bool:
        """Only provisional detections so far (far away or cut by the image edge)."""
        return not bool(self.voxels.firm.any())


def _pose_tuple(pose: Any) -> tuple[float, float, float, float]:
    if hasattr(pose, "x"):
        return float(pose.x), float(pose.z), float(pose.yaw), float(getattr(pose, "pitch", 0.0))
    vals = [float(v) for v in pose]
    return vals[0], vals[1], vals[2], (vals[3] if len(vals) > 3 else 0.0)


def _angle_diff(a: float, b: float) -> float:
    return abs(math.atan2(math.sin(a - b), math.cos(a - b)))


class ObjectGraph:
    """Detections fused into objects; see the module docstring for the rules."""

    def __init__(self, cfg: GraphConfig | None = None):
        self.cfg = cfg or GraphConfig()
        self._objects: dict[int, GraphObject] = {}
        self._next_id = 1

    # -- queries ---------------------------------------------------------------------------------
    def objects(self) -> list[GraphObject]:
        return [self._objects[k] for k in sorted(self._objects)]

    def get(self, obj_id: int) -> GraphObject | None:
        return self._objects.get(obj_id)

    def confirmed(self, label: str | None = None) -> list[GraphObject]:
        """Confirmed, not blacklisted objects (of `label` if given), by id."""
        return [o for o in self.objects()
                if o.confirmed and not o.blacklisted and (label is None or o.label == label)]

    @property
    def blacklisted(self) -> frozenset[int]:
        return frozenset(k for k, o in self._objects.items() if o.blacklisted)

    def __len__(self) -> int:
        return len(self._objects)

    # -- updates ---------------------------------------------------------------------------------
    def add_detection(self, label: str, score: float, points_world: np.ndarray, frame_id: int,
                      camera_pose: Sequence[float] | Any, provisional: bool = False, *,
                      camera_y: float | None = None, floor_y: float = 0.0,
                      box: Sequence[float] | None = None) -> int | None:
        """Fold one detection in; returns the id of the object it joined or created, or None if it
        was dropped (no points, or too near). `camera_pose` is (x, z, yaw, pitch); the camera's
        height is `camera_y`, else floor_y + cfg.camera_height. `provisional`: the caller's flag
        for a box touching the image edge. `box`: the detection's (x1, y1, x2, y2) in its frame, for the
        object's best view. The returned object may be blacklisted."""
        cfg = self.cfg
        pts = np.asarray(points_world, np.float64).reshape(-1, 3)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts) == 0:
            return None
        x, z, yaw, pitch = _pose_tuple(camera_pose)
        cam = np.array([x, floor_y + cfg.camera_height if camera_y is None else camera_y, z])
        rel = pts - cam
        if float(np.sqrt((rel ** 2).sum(axis=1).min())) < cfg.min_distance:
            return None
        fwd = camera_rotation(yaw, pitch) @ np.array([0.0, 0.0, -1.0])
        if float(np.median(rel @ fwd)) > cfg.far_fraction * cfg.max_depth:
            provisional = True
        det = VoxelSet.from_points(pts, cfg.voxel_size, firm=not provisional)

        obj = self._best_match(label, det, det.centroid)
        if obj is None:
            obj = GraphObject(self._next_id, det)
            self._objects[obj.id] = obj
            self._next_id += 1
        else:
            obj.voxels = obj.voxels.merged(det)
            obj._goal_cluster = None
        obj.label_voxels[label] = obj.label_voxels[label].merged(det) if label in obj.label_voxels else det
        obj.votes[label] = obj.votes.get(label, 0.0) + float(score)
        obj.best_scores[label] = max(obj.best_scores.get(label, 0.0), float(score))
        obj.n_detections += 1
        obj.last_frame = max(obj.last_frame, int(frame_id))
        if box is not None:
            seen = BestSeen(int(frame_id), tuple(float(v) for v in box), float(score), not provisional)
            obj.best = _better(obj.best, seen)
        if not provisional:
            self._add_view(obj, View(int(frame_id), x, z, yaw, pitch))
        obj = self._consolidate(obj)
        obj.confirmed = obj.n_views >= cfg.min_views
        return obj.id

    def reject(self, obj_id: int, confidence: float) -> bool:
        """A verifier's "not the target" verdict; returns whether the object is now blacklisted."""
        obj = self._objects.get(obj_id)
        if obj is None:
            return False
        if confidence >= self.cfg.reject_confidence:
            obj.rejections += 1
            if obj.rejections >= self.cfg.max_rejections:
                obj.blacklisted = True
        return obj.blacklisted

    # -- goals and messages ----------------------------------------------------------------------
    def goal_point(self, obj_id: int, agent_xz: Sequence[float]) -> tuple[float, float] | None:
        """World (x, z) to navigate to for an object; None if unknown or blacklisted."""
        obj = self._objects.get(obj_id)
        if obj is None or obj.blacklisted:
            return None
        cluster = self._goal_cluster(obj)
        d2 = (cluster[:, 0] - agent_xz[0]) ** 2 + (cluster[:, 2] - agent_xz[1]) ** 2
        p = cluster[int(np.argmin(d2))]
        return float(p[0]), float(p[2])

    def core_point(self, obj_id: int) -> tuple[float, float] | None:
        """World (x, z) of the object itself: the mean of the voxel points its goal is chosen from;
        None if unknown or blacklisted."""
        obj = self._objects.get(obj_id)
        if obj is None or obj.blacklisted:
            return None
        c = self._goal_cluster(obj).mean(axis=0)
        return float(c[0]), float(c[2])

    def to_message(self, agent_xz: Sequence[float] | None = None) -> list[dict[str, Any]]:
        """Plain (msgpack-able) summary of every object; goals (and cores) only when the agent's (x, z) is given."""
        out = []
        for o in self.objects():
            goal = self.goal_point(o.id, agent_xz) if agent_xz is not None else None
            core = self.core_point(o.id) if goal is not None else None
            out.append({
                "id": o.id, "label": o.label, "score": round(o.score, 4),
                "centroid": [round(float(v), 3) for v in o.centroid], "n_views": o.n_views,
                "confirmed": o.confirmed, "blacklisted": o.blacklisted, "provisional": o.provisional,
                "goal": None if goal is None else [round(goal[0], 3), round(goal[1], 3)],
                "core": None if core is None else [round(core[0], 3), round(core[1], 3)],
                "other_labels": o.other_labels, "merged_ids": o.merged_ids,
                "best_view": None if o.best is None else {"frame_id": o.best.frame_id, "score": round(o.best.score, 4),
                                                          "box": [round(v, 1) for v in o.best.box]},
            })
        return out

    # -- internals -------------------------------------------------------------------------------
    def _goal_cluster(self, obj: GraphObject) -> np.ndarray:
        label = obj.label
        if obj._goal_cluster is not None and obj._goal_cluster[0] == label:
            return obj._goal_cluster[1]
        vox = obj.label_voxels.get(label, obj.voxels)
        weights = vox.firm if vox.firm.any() else vox.counts
        use = weights > 0
        pts, w = vox.points[use], weights[use]
        labels = DBSCAN(eps=self.cfg.dbscan_eps, min_samples=self.cfg.dbscan_min_points).fit(
            pts, sample_weight=w).labels_
        if (labels >= 0).any():
            sizes = np.bincount(labels[labels >= 0], weights=w[labels >= 0])
            pts = pts[labels == int(np.argmax(sizes))]
        obj._goal_cluster = (label, pts)
        return pts

    def _add_view(self, obj: GraphObject, view: View) -> bool:
        cfg = self.cfg
        rot = math.radians(cfg.view_min_rotation_deg)
        for v in obj.views:
            if v.frame_id == view.frame_id:
                return False
            moved = math.hypot(v.x - view.x, v.z - view.z) > cfg.view_min_translation
            turned = max(_angle_diff(v.yaw, view.yaw), _angle_diff(v.pitch, view.pitch)) > rot
            if not (moved or turned):
                return False
        obj.views.append(view)
        return True

    def _matches(self, label: str, vox: VoxelSet, centroid: np.ndarray, box: tuple[np.ndarray, np.ndarray],
                 other: GraphObject) -> int | None:
        """Shared voxel count if `other` may absorb (label, vox), else None."""
        lo, hi = other.voxels.index_box
        boxes_meet = bool((box[0] <= hi).all() and (lo <= box[1]).all())
        shared = other.voxels.overlap(vox) if boxes_meet else 0
        if other.label == label:
            near = float(np.linalg.norm(other.centroid - centroid)) < self.cfg.merge_distance
            return shared if shared > 0 or near else None
        if shared >= self.cfg.cross_label_overlap * min(len(vox), len(other.voxels)) and shared > 0:
            return shared
        return None

    def _best_match(self, label: str, vox: VoxelSet, centroid: np.ndarray,
                    exclude: int | None = None) -> GraphObject | None:
        box = vox.index_box
        best, best_key = None, None
        for o in self._objects.values():
            if o.id == exclude:
                continue
            shared = self._matches(label, vox, centroid, box, o)
            if shared is None:
                continue
            key = (shared, -float(np.linalg.norm(o.centroid - centroid)))
            if best_key is None or key > best_key:
                best, best_key = o, key
        return best

    def _consolidate(self, obj: GraphObject) -> GraphObject:
        """Merge into `obj` every object that now matches it (repeatedly); the lower id survives."""
        while True:
            other = self._best_match(obj.label, obj.voxels, obj.centroid, exclude=obj.id)
            if other is None:
                return obj
            keep, gone = (obj, other) if obj.id < other.id else (other, obj)
            keep.voxels = keep.voxels.merged(gone.voxels)
            keep._goal_cluster = None
            for k, v in gone.votes.items():
                keep.votes[k] = keep.votes.get(k, 0.0) + v
            for k, vox in gone.label_voxels.items():
                keep.label_voxels[k] = keep.label_voxels[k].merged(vox) if k in keep.label_voxels else vox
            for k, v in gone.best_scores.items():
                keep.best_scores[k] = max(keep.best_scores.get(k, 0.0), v)
            for v in gone.views:
                self._add_view(keep, v)
            keep.n_detections += gone.n_detections
            keep.rejections = max(keep.rejections, gone.rejections)
            keep.blacklisted = keep.blacklisted or gone.blacklisted
            keep.last_frame = max(keep.last_frame, gone.last_frame)
            keep.best = _better(keep.best, gone.best)
            keep.merged_ids = sorted({*keep.merged_ids, *gone.merged_ids, gone.id})
            keep.confirmed = keep.n_views >= self.cfg.min_views
            del self._objects[gone.id]
            obj = keep
