"""The mapper stage: folds every `obs` frame into the obstacle map and explored area, extracts
frontiers, and folds each new `detections` message into the object graph.

Writes `map` (obstacles, explored, navigable; centred on the episode's start, the origin in the
meta), `frontiers` (waypoints, padded, count in meta) and `objects` (the object graph as msgpack
meta). A new episode (obs meta `index`) starts empty maps; the finished episode's object graph is
appended to the run folder's objects.jsonl (a swapped or restarted mapper appends again: the last
line of an episode index wins), its map and the path driven written to maps/INDEX.npz
(stages.mapping.episode_map: what the episode's top-down picture is drawn from).

Best views (`objects` with a `views` array, V rows): the mapper keeps the RGB of its recent frames
and of every frame an object's best view names (`views.FrameKeeper`), and carries the best-view
frames of the first V candidates (objects of the target's labels, not blacklisted, in the message's
order) in the rows their `best_view.row` names; a row is rewritten only when its frame changes.
Looks (`looks: L`): the newest frame per heading sector, scaled down, with its pose (`ObjectsMeta.looks`),
for the planner's `choose` panels.

`fold: detections` (the synchronous baselines, triggered by `detections`): each detections message
is the loop's one frame, folded whole: its depth and pose (carried beside the boxes) into the map,
its boxes into the graph, and the outputs carry that frame's id and step. `obs` is then not read.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Literal

import cv2
import msgpack
import numpy as np
from pydantic import BaseModel, Field

from pipeline.ports import Port
from pipeline.stage import Inputs, Out, Outputs, Received, Stage, StageContext, StageParams
from stages.common import messages as m
from stages.mapping.episode_map import PathTrack, write_episode_map
from stages.mapping.fold import fold_detections
from stages.mapping.frontiers import extract_frontiers
from stages.mapping.object_graph import GraphConfig, ObjectGraph
from stages.mapping.obstacle_map import MapConfig, ObstacleMap
from stages.mapping.views import FrameKeeper, SectorLooks, fill_rows


class MapperParams(StageParams):
    # VLFM's band (0.61-0.88 m) suits HM3D's noisy floors; over clean floors a lower start catches the
    # low furniture (beds, toilets, low tables) the robot would otherwise drive into
    min_obstacle_height: float = Field(default=0.61, ge=0)
    px_per_m: float = Field(default=20.0, gt=0)
    max_points: int = Field(default=3000, ge=100)  # per detection mask, subsampled for the graph
    # obs: every frame into the map, the newest detections into the graph; detections: each detections
    # message is one frame, map and graph (a synchronous agent's loop: trigger the mapper by detections)
    fold: Literal["obs", "detections"] = "obs"
    # V: the candidates' best-view frames the objects message carries (its `views` array); 0: none
    best_views: int = Field(default=0, ge=0, le=16)
    # L: heading sectors whose newest frame the objects message carries, scaled to LH x LW (`looks`); 0: none
    looks: int = Field(default=0, ge=0, le=36)
    look_size: tuple[int, int] = (120, 160)  # LH, LW
    # the object graph's distinct view (3 confirm an object): a new frame this far or this turned
    # from every counted one (the paper's reference: 0.1 m or 0.05 rad, about 2.9 deg); 0.25 m or
    # 15 deg until fe9c45d (SR 0.77 against 0.83 on 30 `val` episodes, bump marks at the radius in
    # both; docs/agent.md "Figures")
    view_min_translation_m: float = Field(default=0.1, ge=0)
    view_min_rotation_deg: float = Field(default=2.9, ge=0, le=180)


class MapperStage(Stage):
    Params = MapperParams

    reads = {"obs": m.OBS.only("depth", "pose", "rgb"), "detections": m.DETECTIONS.optional()}
    writes = {"map": m.MAP, "frontiers": m.FRONTIERS, "objects": m.OBJECTS}

    @classmethod
    def dims(cls, params: BaseModel) -> dict[str, int]:
        d = {"V": params.best_views} if params.best_views else {}
        if params.looks:
            d |= {"L": params.looks, "LH": params.look_size[0], "LW": params.look_size[1]}
        return d

    @classmethod
    def ports(cls, params: BaseModel) -> tuple[dict[str, Port], dict[str, Port]]:
        objects = m.OBJECTS
        for group, on in (("views", params.best_views), ("looks", params.looks)):
            objects = objects.requiring(group) if on else objects
        writes = {**cls.writes, "objects": objects}
        if params.fold == "detections":  # the frame comes with its detections
            return {"obs": m.OBS.only("depth", "pose", "rgb").optional(), "detections": m.DETECTIONS}, writes
        return cls.reads, writes

    def setup(self, ctx: StageContext) -> None:
        cv2.setNumThreads(max(1, ctx.threads))  # OpenCV's own pool fights the other stages otherwise
        self.p: MapperParams = ctx.params
        self.cfg = MapConfig(size_px=ctx.dims["S"], px_per_m=self.p.px_per_m,
                             min_obstacle_height=self.p.min_obstacle_height)
        self.capacity = ctx.dims["F"]
        self.episode: int | None = None
        self.episode_id = ""
        self.last_detections = -1
        self.vocabulary = ""  # the detector's label set, from its newest message (kept across episodes)
        self.keeper = FrameKeeper()
        self.views: np.ndarray | None = None  # the `views` rows, when the objects channel carries them
        if ctx.carries("objects", "views"):
            self.views = np.zeros((ctx.dims["V"], ctx.dims["H"], ctx.dims["W"], 3), np.uint8)
        self.view_rows: list[int | None] = [None] * (0 if self.views is None else len(self.views))
        self.looks: SectorLooks | None = None
        if ctx.carries("objects", "looks"):
            self.looks = SectorLooks(ctx.dims["L"], ctx.dims["LH"], ctx.dims["LW"])

    def _reset(self, index: int, episode: str, pose: np.ndarray, cam: m.CameraMeta) -> None:
        """Empty maps centred on the episode's first pose (as VLFM's: the start is the map centre)."""
        self._dump()
        self.episode, self.episode_id = index, episode
        self.map = ObstacleMap(dataclasses.replace(self.cfg, origin_xz=(float(pose[0]), float(pose[1]))))
        self.graph = ObjectGraph(GraphConfig(max_depth=cam.max_depth, camera_height=cam.height,
                                             view_min_translation=self.p.view_min_translation_m,
                                             view_min_rotation_deg=self.p.view_min_rotation_deg))
        self.last_detections = -1
        self.detection_messages = 0
        self.target_labels: list[str] = []
        self.off_map = False
        self.track = PathTrack()
        self.last_look = -1
        self.keeper.clear()
        if self.looks is not None:
            self.looks.clear()

    def step(self, inputs: Inputs) -> Outputs | None:
        dets = inputs.get("detections")  # an optional port unless fold is detections
        frame = dets if self.p.fold == "detections" else inputs.get("obs")
        if frame is None or getattr(frame.meta, "done", False):
            return None
        meta: m.DetectionsMeta | m.ObsMeta = frame.meta
        step = frame.frame_id if self.p.fold == "detections" else meta.step  # the sim's step of the frame
        pose = np.asarray(frame.arrays["pose"], np.float64)
        cam = meta.camera
        if meta.index != self.episode:
            self._reset(meta.index, meta.episode, pose, cam)
        self.track.add(pose)
        obs = inputs.get("obs")
        if obs is not None and "rgb" in obs.arrays and obs.meta.index == self.episode:
            if self.views is not None:
                self.keeper.add(obs.frame_id, obs.arrays["rgb"])
            if self.looks is not None and obs.frame_id != self.last_look:
                self.last_look = obs.frame_id
                self.looks.add(obs.frame_id, obs.arrays["rgb"], obs.arrays["pose"], obs.meta.camera.hfov_deg,
                               obs.meta.camera.height + obs.meta.camera.floor_y)
        try:
            self.map.update(np.asarray(frame.arrays["depth"]), pose, cam.hfov_deg, cam.height, cam.min_depth,
                            cam.max_depth, cam.floor_y)
        except ValueError as exc:  # the robot left the map: keep what it has, say so once
            if not self.off_map:
                self.ctx.log.warning("episode %s: %s; the map stops growing", self.episode_id, exc)
                self.off_map = True
        if dets is not None:
            self.vocabulary = dets.meta.vocabulary
        if dets is not None and dets.frame_id != self.last_detections and dets.meta.index == self.episode:
            self.last_detections = dets.frame_id
            self.detection_messages += 1
            self.target_labels = list(dets.meta.target_labels)
            self.fold_detections(dets)
        cfg = self.map.cfg
        fronts = extract_frontiers(self.map.explored, self.map.obstacles, cfg, navigable=self.map.navigable,
                                   bbox=self.map.explored_bbox)
        fronts.sort(key=lambda f: -f.length_px)
        wp = np.zeros((self.capacity, 2))
        lengths = []
        for i, f in enumerate(fronts[: self.capacity]):
            wp[i] = f.waypoint_xz if f.waypoint_xz is not None else cfg.px_to_world(*f.waypoint_px)
            lengths.append(round(f.length_px / cfg.px_per_m, 2))
        tag = {"index": meta.index, "episode": meta.episode}
        looks = self.looks.looks() if self.looks is not None else []
        objects = self._objects_meta(pose, reserve=len(msgpack.packb(looks)) if looks else 0)
        arrays = {} if self.views is None else {"views": self.views}
        if self.looks is not None:
            arrays["looks"] = self.looks.buf
            objects["looks"] = looks
        return {
            "map": Out({"obstacles": self.map.obstacles, "explored": self.map.explored,
                        "navigable": self.map.navigable},
                       m.MapMeta(**tag, origin_xz=cfg.origin_xz, px_per_m=cfg.px_per_m, step=step)),
            "frontiers": Out({"waypoints": wp}, m.FrontiersMeta(**tag, n=len(lengths), lengths_m=lengths,
                                                                total=len(fronts))),
            "objects": Out(arrays,
                           m.ObjectsMeta(**tag, **objects, target_labels=self.target_labels,
                                         vocabulary=self.vocabulary)),
        }

    def _objects_meta(self, pose: np.ndarray, reserve: int = 0) -> dict:
        """The graph, confirmed and best-scored objects first, cut to what the channel holds."""
        objs = sorted(self.graph.to_message(agent_xz=(pose[0], pose[1])),
                      key=lambda o: (not o["confirmed"], o["blacklisted"], -o["score"]))
        limit = self.ctx.writes["objects"].meta_max - 256 - reserve  # reserve: the looks' bytes
        n = len(objs)
        while n and len(msgpack.packb(objs[:n])) > limit:
            n = n * 3 // 4
        if self.views is not None:
            self._rows(objs[:n])
        return {"objects": objs[:n], "total": len(objs)}

    def _rows(self, objs: list[dict]) -> None:
        """Keep the best-view frames (the candidates' first), and carry the first V candidates' in `views`."""
        targets = set(self.target_labels)
        cands = [o for o in objs if o["label"] in targets and not o["blacklisted"] and o["best_view"]]
        chosen = {o["id"] for o in cands}
        others = [o for o in objs if o["best_view"] and o["id"] not in chosen]
        self.keeper.retain([o["best_view"]["frame_id"] for o in cands + others])
        carried = [o for o in cands if self.keeper.get(o["best_view"]["frame_id"]) is not None][: len(self.views)]
        self.view_rows = fill_rows(self.views, self.view_rows, [o["best_view"]["frame_id"] for o in carried],
                                   self.keeper)
        for i, o in enumerate(carried):
            o["best_view"]["row"] = i

    def _dump(self) -> None:
        if self.episode is None or self.ctx.run_dir is None:
            return
        with open(self.ctx.run_dir / "objects.jsonl", "a") as f:
            f.write(json.dumps({"index": self.episode, "episode": self.episode_id,
                                "detection_messages": self.detection_messages,
                                "objects": self.graph.to_message()}) + "\n")
        write_episode_map(self.ctx.run_dir, self.episode, self.episode_id, self.map, self.track)

    def teardown(self) -> None:
        self._dump()
        self.episode = None

    def fold_detections(self, dets: Received) -> None:
        """Back-project each detection's mask with the depth and pose it was detected on."""
        n = dets.meta.n
        fold_detections(self.graph, dets.meta.labels[:n], dets.arrays["scores"], dets.arrays["boxes"],
                        dets.arrays["masks"], np.asarray(dets.arrays["depth"]),
                        np.asarray(dets.arrays["pose"], np.float64), dets.meta.camera, dets.frame_id,
                        self.p.max_points, lambda i: self.ctx.rng(self.episode_id, dets.frame_id, i))
