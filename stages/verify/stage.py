"""The looker stage: the look (`look.py`, the CPU STAND-IN for "the VLM looks at the crop") run on
each candidate's new best views, in a process of its own, published per object on `look_scores`.

Where it runs, and why its own stage: the detector never idles in the graphs this machine runs
(CenterNet's step, ~136 ms, is longer than the camera's 100 ms between frames: it takes the newest
frame the moment it is free), so "the detector's idle time" would be no time, or a look (a 512 x 512
reference run, ~0.3 s alone) taken out of its frames: the blind gap the issue forbids stalling. A
process of its own shares the CPU instead, and the scheduler decides who waits: the stage lowers
its own priority at setup (`nice`, 10 by default: the detector, the control loop and the sim come
first) and looks at most once per step, and at most once every `min_interval_s`. The detector's
blind gap with the looker busy, measured: docs/agent.md ("The look").

Each step (triggered by `objects`) takes the candidates the mapper carries a best view of (the
`views` rows: objects of the target's labels, confirmed first), finds the first whose best-view
frame it has not scored yet, scores that one view, and publishes every object it has looked at this
episode: its score across its views (`LookConfig.aggregate`), the view count, the newest view's
score and frame. Per object at most `max_views` views are scored. A new episode (the objects'
`index`) starts afresh, and so does an object the object graph relabels. Labels outside
CenterNet's (the `semantic` stand-in's categories) are not looked at (logged once).

Per episode in episodes.jsonl: `looks` (views scored) and `look_ms_p50`/`look_ms_p95` (wall time
of a look).
"""

from __future__ import annotations

import os

import numpy as np
from pydantic import Field

from pipeline.stage import Inputs, Out, Outputs, Stage, StageContext, StageParams
from stages.common import messages as m
from stages.verify.look import LookConfig, Looker, aggregate
from stages.verify.messages import LOOK_SCORES, MAX_OBJECTS, LookScore, LookScoresMeta


class LookerParams(StageParams):
    look: LookConfig = LookConfig()
    # the process's niceness, raised to this at setup (never lowered; not under lockstep, whose time
    # is virtual): the detector and the control loop first, the look in what CPU is left
    nice: int = Field(default=10, ge=0, le=19)
    min_interval_s: float = Field(default=0.0, ge=0)  # at most one look this often (the run's clock)
    max_views: int = Field(default=8, ge=1)  # views scored per object
    # measurement only: a look on every step when there is nothing new to look at (at the first
    # carried candidate, or, with none, at the middle of the first `views` row: a look's cost does not
    # depend on the pixels), its score thrown away: the looker at its busiest, what it costs at worst
    always: bool = False


class LookerStage(Stage):
    Params = LookerParams
    reads = {"objects": m.OBJECTS.requiring("views")}
    writes = {"look_scores": LOOK_SCORES}

    def setup(self, ctx: StageContext) -> None:
        self.p: LookerParams = ctx.params
        if self.p.nice and not ctx.lockstep:  # before torch starts any thread: they inherit it
            os.nice(max(0, self.p.nice - os.nice(0)))
        self.looker = self.build_looker(ctx)
        self.looker.score_view(np.zeros((ctx.dims["H"], ctx.dims["W"], 3), np.uint8), (0.0, 0.0, 8.0, 8.0),
                               "chair")  # the first run of a graph costs seconds: not on the clock
        self.episode: int | None = None
        self.seen: dict[int, list[tuple[int, float]]] = {}  # object id -> (frame id, score) per view scored
        self.labels: dict[int, str] = {}
        self.order: list[int] = []  # object ids, the most recently looked at last
        self.last_ns: int | None = None
        self.walls_ms: list[float] = []
        self.skipped: set[str] = set()

    def build_looker(self, ctx: StageContext) -> Looker:
        """The looker (its own CenterNet, `look.runner`, on the stage's threads); tests may replace it."""
        from stages.detect.centernet import CenterNetDetector

        return Looker(self.p.look, CenterNetDetector(runner=self.p.look.runner, threads=ctx.threads))

    def step(self, inputs: Inputs) -> Outputs | None:
        ob = inputs["objects"]
        if ob is None:
            return None
        meta: m.ObjectsMeta = ob.meta
        if meta.index != self.episode:
            self._report()
            self.episode = meta.index
            self.seen, self.labels, self.order = {}, {}, []
        now = self.ctx.now_ns()
        if self.last_ns is not None and now - self.last_ns < self.p.min_interval_s * 1e9:
            return None
        pick = self._next(meta)
        if pick is None and self.p.always:
            self._busy(ob)
            return None
        if pick is None:
            return None
        obj, bv = pick
        views = np.asarray(ob.arrays["views"])
        t0 = self.ctx.now_ns()
        s = self.looker.score_view(views[bv.row], bv.box, obj.label)
        self.walls_ms.append((self.ctx.now_ns() - t0) / 1e6)
        self.last_ns = now
        self.seen.setdefault(obj.id, []).append((bv.frame_id, s))
        self.labels[obj.id] = obj.label
        if obj.id in self.order:
            self.order.remove(obj.id)
        self.order.append(obj.id)
        return {"look_scores": Out({}, LookScoresMeta(index=meta.index, episode=meta.episode,
                                                      objects=self._results()))}

    def _busy(self, ob) -> None:
        """`always`: one more look, its score thrown away."""
        views = np.asarray(ob.arrays["views"])
        o = next((o for o in ob.meta.objects if o.best_view is not None and o.best_view.row >= 0
                  and o.label in self.labels.values()), None)
        h, w = views.shape[1:3]
        row, box, label = (0, (w / 4, h / 4, 3 * w / 4, 3 * h / 4), "chair") if o is None else (
            o.best_view.row, o.best_view.box, o.label)
        t0 = self.ctx.now_ns()
        self.looker.score_view(views[row], box, label)
        self.walls_ms.append((self.ctx.now_ns() - t0) / 1e6)
        self.last_ns = t0

    def _next(self, meta: m.ObjectsMeta) -> tuple[m.MapObject, m.BestView] | None:
        """The first carried candidate whose best view is not scored yet (the message's order: its priority)."""
        from stages.detect.centernet import COCO_LABELS

        targets = set(meta.target_labels)
        for o in meta.objects:
            bv = o.best_view
            if bv is None or bv.row < 0 or o.blacklisted or o.label not in targets:
                continue
            if o.label not in COCO_LABELS:
                if o.label not in self.skipped:
                    self.skipped.add(o.label)
                    self.ctx.log.warning("look: %r is not a CenterNet label: not looked at", o.label)
                continue
            if self.labels.get(o.id, o.label) != o.label:  # relabelled by the object graph: a fresh look
                self.seen.pop(o.id, None)
            done = self.seen.get(o.id, [])
            if len(done) >= self.p.max_views or any(f == bv.frame_id for f, _ in done):
                continue
            return o, bv
        return None

    def _results(self) -> list[LookScore]:
        out = []
        for oid in self.order[-MAX_OBJECTS:]:
            views = self.seen[oid]
            out.append(LookScore(id=oid, label=self.labels[oid], views=len(views), frame_id=views[-1][0],
                                 view_score=views[-1][1],
                                 score=aggregate([s for _, s in views], self.p.look.aggregate)))
        return out

    def _report(self) -> None:
        if self.episode is None:
            return
        w = np.asarray(self.walls_ms, float)
        self.ctx.write_record("episodes", self.episode, {
            "looks": len(w), **({"look_ms_p50": round(float(np.percentile(w, 50)), 1),
                                 "look_ms_p95": round(float(np.percentile(w, 95)), 1)} if len(w) else {})})
        self.walls_ms = []

    def teardown(self) -> None:
        self._report()
