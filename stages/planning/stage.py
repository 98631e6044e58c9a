"""The planner stage: RTNav's decision loop (~20 Hz) over the state, the maps' frontiers and object
graph, navigation's status and the VLM's answers; it writes the goal and the VLM requests.

It never waits for the VLM: requests go out on a ring and answers fold in when they arrive. Every
decision is appended, with its time, inputs and reason, to `decisions.jsonl` in the run folder.
"""

from __future__ import annotations

import json
from typing import IO, Literal

import numpy as np
from pydantic import Field

from pipeline.stage import Inputs, Out, Outputs, Stage, StageContext, StageParams
from stages.common import messages as m
from stages.planning.policy import PolicyConfig, Request, RtnavPolicy, View
from stages.planning.synonyms import VocabularyRanker, vocabulary_of


class PlannerParams(StageParams):
    policy: PolicyConfig = PolicyConfig()  # every number the decisions take; the backend's thresholds here
    # RTNav's synonyms step at each episode's start (needs the VLM and a `queries` channel to the
    # detector); `vocabulary` names the detector's label set: coco (centernet), categories
    # (semantic), open (owlv2)
    synonyms: bool = False
    vocabulary: Literal["coco", "categories", "open"] = "coco"
    synonym_floor: float = Field(default=0.5, ge=0, le=1)  # MiniLM similarity a label needs to be asked about


class PlannerStage(Stage):
    Params = PlannerParams
    reads = {"state": m.STATE, "frontiers": m.FRONTIERS, "objects": m.OBJECTS, "nav_status": m.NAV_STATUS,
             "vlm_answers": m.VLM_ANSWERS.optional()}
    writes = {"goal": m.GOAL, "vlm_requests": m.VLM_REQUESTS.optional(), "queries": m.QUERIES.optional()}

    def setup(self, ctx: StageContext) -> None:
        p: PlannerParams = ctx.params
        self.has_vlm = "vlm_requests" in ctx.channels
        ranker = None
        if p.synonyms and self.has_vlm:
            ranker = VocabularyRanker(vocabulary_of(p.vocabulary), floor=p.synonym_floor)
            ranker(["warm up"])  # the embedding model loads now, not on the clock
            if "queries" not in ctx.channels:
                ctx.log.warning("synonyms: no queries channel to the detector; confirmed synonyms only logged")
        self.policy = RtnavPolicy(p.policy, ranker)
        self.log: IO[str] | None = open(ctx.run_dir / "decisions.jsonl", "a") if ctx.run_dir else None  # noqa: SIM115
        self.records: list[dict] = []  # kept when there is no run folder (unit tests)
        self.outbox: list[Request] = []
        self.episode: int | None = None
        self.calls: dict[str, int] = {}
        self.latencies: list[float] = []
        self.vlm_errors: dict[str, int] = {}

    def step(self, inputs: Inputs) -> Outputs | None:
        state = inputs["state"]
        if state is None or state.meta.done:
            return None
        s: m.StateMeta = state.meta
        now_s = state.write_ns / 1e9
        fr, ob, nav = inputs["frontiers"], inputs["objects"], inputs["nav_status"]
        frontiers = []
        if fr is not None and fr.meta.index == s.index:
            frontiers = [tuple(p) for p in np.asarray(fr.arrays["waypoints"])[: fr.meta.n].tolist()]
        objects, labels = ([], []) if ob is None or ob.meta.index != s.index else (ob.meta.objects,
                                                                                   ob.meta.target_labels)
        answers = [a.meta for a in inputs.get("vlm_answers") or []]
        if s.index != self.episode:
            self._report()
            self.episode = s.index
        for a in answers:
            if a.index == s.index:
                self.latencies.append(a.latency_ms)
                if a.error:
                    self.vlm_errors[a.error] = self.vlm_errors.get(a.error, 0) + 1
        x, z, yaw, _ = (float(v) for v in state.arrays["pose"])
        view = View(now_s, s.index, s.category, (x, z, yaw), frontiers, objects, labels,
                    nav.meta if nav is not None and nav.meta.index == s.index else None, answers)
        self.policy.expire(now_s)
        decision = self.policy.tick(view)
        out: Outputs = {"goal": Out({}, decision.goal)}
        self.outbox += decision.requests
        self.outbox = [r for r in self.outbox if r.deadline_s > now_s]
        if self.has_vlm and self.outbox:  # one message per port and step: the rest go next tick (50 ms)
            req = self.outbox.pop(0)
            self.calls[req.kind] = self.calls.get(req.kind, 0) + 1
            out["vlm_requests"] = Out({}, m.VlmRequestMeta(
                id=req.id, kind=req.kind, index=s.index, target=s.category, text=req.text,
                candidates=req.candidates, points=req.points, deadline_ns=int(req.deadline_s * 1e9)))
        if decision.queries is not None and "queries" in self.ctx.channels:
            out["queries"] = Out({}, m.QueriesMeta(index=s.index, episode=s.episode, labels=decision.queries))
        for rec in decision.records:
            self._write(rec)
        return out

    def _write(self, rec: dict) -> None:
        if self.log is None:
            self.records.append(rec)
            return
        self.log.write(json.dumps(rec) + "\n")
        self.log.flush()

    def _report(self) -> None:
        """The episode's VLM figures: calls by kind, answer latency p50/p95, errors by kind."""
        if self.episode is not None:
            lat = np.asarray(self.latencies) if self.latencies else None
            self.ctx.write_record("episodes", self.episode, {
                "vlm_calls": dict(self.calls), "vlm_errors": dict(self.vlm_errors),
                "vlm_latency_p50_ms": round(float(np.percentile(lat, 50)), 1) if lat is not None else None,
                "vlm_latency_p95_ms": round(float(np.percentile(lat, 95)), 1) if lat is not None else None})
        self.calls, self.latencies, self.vlm_errors = {}, [], {}

    def teardown(self) -> None:
        self._report()
        if self.log is not None:
            self.log.close()
            self.log = None
