"""The planner stage: RTNav's decision loop (~10 Hz) over the state, the maps' frontiers and object
graph, navigation's status and the VLM's answers; it writes the goal and the VLM requests.

It never waits for the VLM: requests go out on a ring (all of a step's in that step) and answers
fold in when they arrive. Its clock is the context's (`ctx.now_ns()`), the one the VLM's deadlines
are on. Every decision is appended, with its time, inputs and reason, to `decisions.jsonl` in the
run folder. The synonyms step ranks the labels of the vocabulary the detector reports in (the
objects' `vocabulary`), so planner and detector never have to agree on it by hand.

Per episode it reports what only it knows (the VLM stage reports the calls, errors and latencies):
`planner_requests` (requests sent, by kind) and `planner_ignored` (answers it could not use, by why:
`choice_stale`, `choice_ignored`, `verdict_ignored`, `synonyms_ignored`).
"""

from __future__ import annotations

import json
from collections import Counter
from typing import IO

import numpy as np
from pydantic import Field

from pipeline.stage import Inputs, Out, Outputs, Stage, StageContext, StageParams
from stages.common import messages as m
from stages.planning.policy import PolicyConfig, RtnavPolicy, View
from stages.planning.synonyms import VOCABULARIES, VocabularyRanker, vocabulary_of

IGNORED = ("choice_stale", "choice_ignored", "verdict_ignored", "synonyms_ignored")


class PlannerParams(StageParams):
    policy: PolicyConfig = PolicyConfig()  # every number the decisions take; the backend's thresholds here
    # RTNav's synonyms step at each episode's start (needs the VLM and a `queries` channel to the detector)
    synonyms: bool = False
    synonym_floor: float = Field(default=0.5, ge=0, le=1)  # MiniLM similarity a label needs to be asked about


class PlannerStage(Stage):
    Params = PlannerParams
    reads = {"state": m.STATE, "frontiers": m.FRONTIERS, "objects": m.OBJECTS, "nav_status": m.NAV_STATUS,
             "vlm_answers": m.VLM_ANSWERS.optional()}
    writes = {"goal": m.GOAL, "vlm_requests": m.VLM_REQUESTS.optional(), "queries": m.QUERIES.optional()}

    def setup(self, ctx: StageContext) -> None:
        p: PlannerParams = ctx.params
        self.has_vlm = "vlm_requests" in ctx.channels
        self.vocabulary = ""  # the detector's, from the objects
        self.rankers: dict[str, VocabularyRanker] = {}
        if p.synonyms and self.has_vlm:
            from stages.detect.vocab import default_embedder

            embed = default_embedder()  # one model for every vocabulary, loaded now, not on the clock
            self.rankers = {v: VocabularyRanker(vocabulary_of(v), embed=embed, floor=p.synonym_floor)
                            for v in VOCABULARIES}
            for ranker in self.rankers.values():
                ranker(["warm up"])  # the first ranking's costs paid at setup
            if "queries" not in ctx.channels:
                ctx.log.warning("synonyms: no queries channel to the detector; confirmed synonyms only logged")
        self.policy = RtnavPolicy(p.policy, self._rank if self.rankers else None)
        self.log: IO[str] | None = open(ctx.run_dir / "decisions.jsonl", "a") if ctx.run_dir else None  # noqa: SIM115
        self.records: list[dict] = []  # kept when there is no run folder (unit tests)
        self.episode: int | None = None
        self.held: list[m.VlmAnswerMeta] = []  # synonyms answers waiting for the detector's vocabulary
        self.sent: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()

    def _rank(self, aliases: list[str]) -> list[str]:
        """The detector's labels nearest to the VLM's aliases, in the vocabulary it reports in."""
        ranker = self.rankers.get(self.vocabulary)
        if ranker is None:  # an answer is held until the vocabulary is known: a name no ranker has
            self.ctx.log.warning("synonyms: the detector's vocabulary %r has no ranker", self.vocabulary)
            return []
        return ranker(aliases)

    def step(self, inputs: Inputs) -> Outputs | None:
        state = inputs["state"]
        if state is None or state.meta.done:
            return None
        s: m.StateMeta = state.meta
        now_s = self.ctx.now_ns() / 1e9
        fr, ob, nav = inputs["frontiers"], inputs["objects"], inputs["nav_status"]
        frontiers = []
        if fr is not None and fr.meta.index == s.index:
            frontiers = [tuple(p) for p in np.asarray(fr.arrays["waypoints"])[: fr.meta.n].tolist()]
        objects, labels = [], []
        if ob is not None and ob.meta.index == s.index:
            objects, labels = ob.meta.objects, ob.meta.target_labels
            self.vocabulary = ob.meta.vocabulary or self.vocabulary
        answers = self.held + [a.meta for a in inputs.get("vlm_answers") or []]
        # the synonyms proposal is ranked in the detector's vocabulary: held until it is known
        self.held = [a for a in answers if a.kind == "synonyms" and self.rankers and not self.vocabulary]
        answers = [a for a in answers if a not in self.held]
        if s.index != self.episode:
            self._report()
            self.episode = s.index
        x, z, yaw, _ = (float(v) for v in state.arrays["pose"])
        view = View(now_s, s.index, s.category, (x, z, yaw), frontiers, objects, labels,
                    nav.meta if nav is not None and nav.meta.index == s.index else None, answers)
        self.policy.expire(now_s)
        decision = self.policy.tick(view)
        out: Outputs = {"goal": Out({}, decision.goal)}
        if self.has_vlm and decision.requests:
            self.sent.update(r.kind for r in decision.requests)
            out["vlm_requests"] = [Out({}, m.VlmRequestMeta(
                id=r.id, kind=r.kind, index=s.index, target=s.category, text=r.text, candidates=r.candidates,
                points=r.points, deadline_ns=int(r.deadline_s * 1e9))) for r in decision.requests]
        if decision.queries is not None and "queries" in self.ctx.channels:
            out["queries"] = Out({}, m.QueriesMeta(index=s.index, episode=s.episode, labels=decision.queries))
        for rec in decision.records:
            if rec["kind"] in IGNORED:
                self.ignored[rec["kind"]] += 1
            self._write(rec)
        return out

    def _write(self, rec: dict) -> None:
        if self.log is None:
            self.records.append(rec)
            return
        self.log.write(json.dumps(rec) + "\n")
        self.log.flush()

    def _report(self) -> None:
        """The episode's figures that only the planner knows."""
        if self.episode is not None:
            self.ctx.write_record("episodes", self.episode, {"planner_requests": dict(self.sent),
                                                             "planner_ignored": dict(self.ignored)})
        self.sent, self.ignored = Counter(), Counter()

    def teardown(self) -> None:
        self._report()
        if self.log is not None:
            self.log.close()
            self.log = None
