"""Message builders the stage tests share: the robot's limits and camera, and plain `Received`
messages for the state, map, goal and path channels (episode 0, "e"). Test modules import from here,
never from each other."""

from __future__ import annotations

import copy
from typing import ClassVar

import numpy as np

from pipeline.ports import Port
from pipeline.stage import Inputs, Out, Outputs, Received, Stage, StageContext, received
from shm.layout import ArraySpec, MessageSpec
from stages.common import messages as m
from stages.planning.stage import PlannerStage

CAMERA = m.CameraMeta(hfov_deg=79.0, height=0.88, min_depth=0.5, max_depth=5.0, floor_y=0.0)
LIMITS = m.LimitsMeta(v_max=0.25, w_max=0.52, radius=0.18)


def state(step: int, pose=(0.0, 0.0, 0.0, 0.0), collided: bool = False, cmd_step: int | None = None,
          acting: bool = False, category: str = "couch") -> Received:
    meta = m.StateMeta(index=0, episode="e", step=step, scene="s", category=category, sim_time=step / 30,
                       done=False, cmd_step=step - 1 if cmd_step is None else cmd_step, collided=collided,
                       acting=acting, limits=LIMITS)
    return received({"pose": np.array(pose, np.float64)}, meta, seq=step)


def grid(free: np.ndarray, seq: int = 1, step: int = -1) -> Received:
    return received({"navigable": free}, m.MapMeta(index=0, episode="e", origin_xz=(0.0, 0.0), px_per_m=20.0,
                                                   step=step), seq=seq)


def goal(kind: str, gid: int = 1, x: float = 0.0, z: float = 0.0, reason: str = "") -> Received:
    return received({}, m.GoalMeta(index=0, episode="e", id=gid, kind=kind, x=x, z=z, reason=reason))


def path(pts: list[tuple[float, float]], gid: int = 1, status: str = "ok", map_step: int = -1,
         bumps: int = 0) -> Received:
    arr = np.zeros((64, 2))
    arr[:len(pts)] = np.reshape(pts, (-1, 2))
    return received({"points": arr}, m.PathMeta(index=0, episode="e", goal_id=gid, status=status, n=len(pts),
                                                map_step=map_step, bumps=bumps, replans=1))



RECORDED = ["frames", "events", "goal", "path"]


class GoalSource(Stage):
    """A planner stand-in for the recording tests: a point goal and a 3-point path each step (typed
    metas, so the recorder writes Foxglove topics for them)."""

    writes = {"goal": m.GOAL, "path": m.PATH}

    def setup(self, ctx: StageContext) -> None:
        self.count = 0
        self.rng = np.random.default_rng(0)

    def step(self, inputs: Inputs) -> Outputs:
        self.count += 1
        k = self.count
        goal = m.GoalMeta(index=0, episode="e", id=k, kind="point", x=0.1 * k, z=-0.2 * k)
        path = m.PathMeta(index=0, episode="e", goal_id=k, status="ok", n=3)
        return {"goal": Out({}, goal, sim_time=k / 10, frame_id=k),
                "path": Out({"points": self.rng.normal(size=(8, 2))}, path, sim_time=k / 10, frame_id=k)}


class Collect(Stage):
    """Keeps every new message of its ports, class-wide by run id (a test reads them after the run)."""

    reads = {ch: Port(any_arrays=True, kind=None) for ch in RECORDED}
    got: ClassVar[dict[str, dict[str, list[Received]]]] = {}

    def setup(self, ctx: StageContext) -> None:
        from stages.record.sink import NewMessages

        self.new = NewMessages()
        self.mine = Collect.got.setdefault(ctx.run, {ch: [] for ch in RECORDED})

    def step(self, inputs: Inputs) -> Outputs | None:
        for port, msg in self.new(inputs):
            self.mine[port].append(copy.deepcopy(msg))
        return None


def record_graph_doc() -> dict:
    """A graph for the recording tests: a frame source (slot), a burst (ring), a goal and a path (typed metas)
    and a consumer of all four."""
    return {"channels": {"frames": {"kind": "slot", "meta_max": 256,
                                    "arrays": {"rgb": {"dtype": "uint8", "shape": [6, 8, 3]}}},
                         "events": {"kind": "ring", "depth": 16},
                         "goal": {"kind": "slot"},
                         "path": {"kind": "slot", "arrays": {"points": {"dtype": "float64", "shape": [8, 2]}}}},
            "stages": {"camera": {"impl": "stages.toy:FrameSource", "rate_hz": 30, "budget_ms": 10,
                                  "writes": ["frames"]},
                       "burst": {"impl": "stages.toy:Burst", "rate_hz": 30, "budget_ms": 10,
                                 "writes": {"out": "events"}, "params": {"size": 2}},
                       "planner": {"impl": "tests.stages.builders:GoalSource", "rate_hz": 30, "budget_ms": 10,
                                   "writes": ["goal", "path"]},
                       "collect": {"impl": "tests.stages.builders:Collect", "rate_hz": 30, "budget_ms": 10,
                                   "reads": RECORDED}}}


def with_arrays(stage_cls: type[Stage], arrays: dict[str, dict[str, tuple[str, tuple[int, ...]]]],
                params: dict | None = None, dims: dict[str, int] | None = None, **kw) -> Stage:
    """`stage_cls.for_test(...)` whose channels also hold the optional `arrays` given per port (name ->
    (dtype, shape)), as a graph that declares them would: set up after they are added."""
    ctx = StageContext.for_test(stage_cls, params, dims, **kw)
    for port, extra in arrays.items():
        specs = ctx.reads if port in ctx.reads else ctx.writes
        old = specs[port]
        added = (ArraySpec(n, np.dtype(d).str, tuple(s)) for n, (d, s) in extra.items())
        specs[port] = MessageSpec((*old.arrays, *added), meta_max=old.meta_max)
    stage = stage_cls()
    stage.ctx = ctx
    stage.setup(ctx)
    return stage


def noise_frame(h: int = 240, w: int = 320, seed: int = 0) -> np.ndarray:
    """An RGB frame of random pixels, never pure red (green and blue never 0): a copy or crop of it checks exactly."""
    rgb = np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)
    rgb[..., 1:] |= 1
    return rgb


def candidate(oid: int = 7, label: str = "couch", box=(100.0, 80.0, 180.0, 150.0), frame_id: int = 42, row: int = 0,
              other_labels: tuple[str, ...] = ("bed",), x: float = 0.0, z: float = -3.0) -> m.MapObject:
    """A confirmed candidate object whose best view is row `row` of the objects message's `views`."""
    return m.MapObject(id=oid, label=label, score=0.7, centroid=(x, 0.5, z), n_views=3, confirmed=True,
                       blacklisted=False, provisional=False, goal=(x, z), other_labels=list(other_labels),
                       best_view=m.BestView(frame_id=frame_id, box=box, score=0.7, row=row))


LOOK_H, LOOK_W = 60, 80


def objects_with_views(objs: list[m.MapObject], views: np.ndarray, target_labels=("couch",),
                       looks: list[m.Look] = (), looks_rgb: np.ndarray | None = None) -> Received:
    if looks_rgb is None:
        looks_rgb = np.zeros((4, LOOK_H, LOOK_W, 3), np.uint8)
    return received({"views": views, "looks": looks_rgb},
                    m.ObjectsMeta(index=0, episode="e", objects=objs, total=len(objs), looks=list(looks),
                                  target_labels=list(target_labels), vocabulary="coco"))


def look(row: int, frame_id: int, x: float = 0.0, z: float = 0.0, yaw: float = 0.0) -> m.Look:
    """A look from (x, z) facing `yaw`, level, the camera 0.88 m up with a 79 deg FoV."""
    return m.Look(frame_id=frame_id, pose=(x, z, yaw, 0.0), hfov_deg=79.0, camera_y=0.88, row=row)


def planner_with_pictures(ih: int = 240, iw: int = 320, h: int = 240, w: int = 320, v: int = 2) -> Stage:
    """The planner with a request ring that carries ih x iw pictures and objects that carry v views of
    h x w and 4 looks of LOOK_H x LOOK_W."""
    return with_arrays(PlannerStage, {"vlm_requests": {"image": ("uint8", (ih, iw, 3))},
                                      "objects": {"views": ("uint8", (v, h, w, 3)),
                                                  "looks": ("uint8", (4, LOOK_H, LOOK_W, 3))}},
                       dims={"F": 8, "IH": ih, "IW": iw, "V": v, "H": h, "W": w, "L": 4, "LH": LOOK_H,
                             "LW": LOOK_W})
