"""The planner stage: RTNav's decision loop (~10 Hz) over the state, the maps' frontiers and object
graph, navigation's status and the VLM's answers; it writes the goal and the VLM requests.

It never waits for the VLM: requests go out on a ring (all of a step's in that step) and answers
fold in when they arrive. Its clock is the context's (`ctx.now_ns()`), the one the VLM's deadlines
are on. Every decision is appended, with its time, inputs and reason, to `decisions.jsonl` in the
run folder. The synonyms step ranks the labels of the vocabulary the detector reports in (the
objects' `vocabulary`), so planner and detector never have to agree on it by hand.

Pictures (the `vlm_requests` ring declares an `image` array, IH x IW): a verify request carries the
frame its object was best seen in, from the `objects` message's `views` row the object's
`best_view.row` names, with the expanded box in red (`pictures.py`); a choose request carries one
numbered panel per candidate frontier, drawn from the objects message's `looks`; a request without a
picture (no row for the object, no looks, synonyms) carries zeros and `image: null`. Without the array every request
is words only.

The look verifiers (`policy: {verifier: {name: look}}` or `both`) read the looker stage's per-object
results (`look_scores`, stages.verify: the CPU stand-in for the VLM looking at the crop); the port
is then required, and `both` requires the VLM's rings too.

Per episode it reports what only it knows (the VLM stage reports the calls, errors and latencies):
`planner_requests` (requests sent, by kind), `planner_pictures` (of them, those that carried a picture,
by kind) and `planner_ignored` (answers it could not use, by why:
`choice_stale`, `choice_ignored`, `verdict_ignored`, `synonyms_ignored`).

`per_frame` (the synchronous baselines): one decision per mapper frame (a new `objects` message,
with the `frontiers` of the same frame), the goal stamped with that frame's id; trigger it by
`objects`. `blocking` adds the synchronous LLM-guided agents' wait: a decision that asked the VLM
publishes no goal; the planner (then on a timer, to see the answers come in) waits until every
question of it is answered or expired, and decides again on the same frame with the answers
(at most `MAX_ROUNDS` rounds a frame; the wait also ends on the context's clock past the questions'
deadlines and grace, should no answer ever come). `policy_clock: sim` runs the policy's timers (its
watchdogs, the deadlines it sets) on the sim time of the newest state: in `sync` they then count the
world's time, about one second an action, as a synchronous agent's count its steps, whatever the
machine's speed; in `real` the sim time is the wall clock's. The requests' deadlines are always
sent on the context's clock (the VLM stage's). Per episode: `planner_frames`, `planner_frame_mismatches`
(frontiers of another frame than the objects: 0 in a strict loop), `planner_wait_s` (time blocked).
"""

from __future__ import annotations

import dataclasses
import json
from collections import Counter
from dataclasses import dataclass
from typing import IO, Literal

import numpy as np
from pydantic import BaseModel, Field, model_validator

from pipeline.ports import Port
from pipeline.stage import Inputs, Out, Outputs, Received, Stage, StageContext, StageParams
from stages.common import messages as m
from stages.planning.pictures import choose_picture, into, verify_picture
from stages.planning.policy import (
    BothVerifier,
    DetectorVerifier,
    LookVerifier,
    PolicyConfig,
    Request,
    RtnavPolicy,
    View,
)
from stages.planning.synonyms import VOCABULARIES, VocabularyRanker, vocabulary_of
from stages.verify.messages import LOOK_SCORES

IGNORED = ("choice_stale", "choice_ignored", "verdict_ignored", "synonyms_ignored")
MAX_ROUNDS = 4  # blocking: decisions on one frame that may wait for answers (each round folds the last's)


class PlannerParams(StageParams):
    policy: PolicyConfig = PolicyConfig()  # every number the decisions take; the backend's thresholds here
    # RTNav's synonyms step at each episode's start (needs the VLM and a `queries` channel to the detector)
    synonyms: bool = False
    synonym_floor: float = Field(default=0.5, ge=0, le=1)  # MiniLM similarity a label needs to be asked about
    per_frame: bool = False  # one decision per mapper frame (the synchronous loop; trigger: objects)
    blocking: bool = False  # per_frame: a decision that asked the VLM waits for the answers (run on a timer)
    policy_clock: Literal["context", "sim"] = "context"  # the policy's time: the context's, or the state's sim time

    @model_validator(mode="after")
    def _blocking_is_per_frame(self) -> PlannerParams:
        if self.blocking and not self.per_frame:
            raise ValueError("blocking waits within a frame's decision: it needs per_frame: true")
        return self


@dataclass
class Waiting:
    """A blocking decision waiting for the VLM: the frame's view, the questions, since when."""

    view: View
    frame_id: int
    ids: list[int]
    rounds: int
    since_ns: int  # on the context's clock
    until_ns: int  # ... when the questions' deadlines and grace have passed


class PlannerStage(Stage):
    Params = PlannerParams
    reads = {"state": m.STATE, "frontiers": m.FRONTIERS, "objects": m.OBJECTS, "nav_status": m.NAV_STATUS,
             "vlm_answers": m.VLM_ANSWERS.optional(), "look_scores": LOOK_SCORES.optional()}
    writes = {"goal": m.GOAL, "vlm_requests": m.VLM_REQUESTS.optional(), "queries": m.QUERIES.optional()}

    @classmethod
    def ports(cls, params: BaseModel) -> tuple[dict[str, Port], dict[str, Port]]:
        """The look verifiers read the looker stage's results: `look_scores` is then required (and
        `both` asks the VLM too: its rings)."""
        verifier = params.policy.verifier
        if not isinstance(verifier, LookVerifier):
            return cls.reads, cls.writes
        reads = {**cls.reads, "look_scores": LOOK_SCORES.only(required=True)}
        if isinstance(verifier, BothVerifier):
            reads["vlm_answers"] = m.VLM_ANSWERS
            return reads, {**cls.writes, "vlm_requests": m.VLM_REQUESTS}
        return reads, cls.writes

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
        self.sent: Counter[str] = Counter()
        self.pictures: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()
        # per_frame
        self.frame_key: tuple[int, int] | None = None  # (episode index, frame id) last decided on
        self.inbox: list[m.VlmAnswerMeta] = []  # answers not folded yet
        self.waiting: Waiting | None = None
        self.frames = self.mismatches = 0
        self.wait_s = 0.0
        self.picture_shape: tuple[int, int, int] | None = None  # the request ring's `image` array (IH, IW, 3)
        if self.has_vlm and ctx.carries("vlm_requests", "image"):
            self.picture_shape = (ctx.dims["IH"], ctx.dims["IW"], 3)
            self.blank = np.zeros(self.picture_shape, np.uint8)
        self.objects_in: Received | None = None  # this step's objects message (its views rows)

    def _rank(self, aliases: list[str]) -> list[str]:
        """The detector's labels nearest to the VLM's aliases, in the vocabulary it reports in."""
        ranker = self.rankers.get(self.vocabulary)
        if ranker is None:  # an answer is held until the vocabulary is known: a name no ranker has
            self.ctx.log.warning("synonyms: the detector's vocabulary %r has no ranker", self.vocabulary)
            return []
        return ranker(aliases)

    def _check_vetoes(self) -> None:
        """Once the detector's vocabulary is known: say which veto labels it never reports."""
        verifier = self.ctx.params.policy.verifier
        labels = vocabulary_of(self.vocabulary) if self.vocabulary in VOCABULARIES else None
        if not isinstance(verifier, DetectorVerifier) or labels is None:  # open vocabulary: any label may come
            return
        if outside := verifier.veto_labels_outside(labels):
            self.ctx.log.warning("verifier.veto: %s never reported by the detector (vocabulary %s): "
                                 "those vetoes cannot apply", ", ".join(map(repr, outside)), self.vocabulary)

    def step(self, inputs: Inputs) -> Outputs | None:
        state = inputs["state"]
        if state is None or state.meta.done:
            return None
        s: m.StateMeta = state.meta
        self.ctx_ns = self.ctx.now_ns()
        now_s = s.sim_time if self.ctx.params.policy_clock == "sim" else self.ctx_ns / 1e9
        ob = inputs["objects"]
        self.objects_in = ob if ob is not None and ob.meta.index == s.index else None
        if ob is not None and ob.meta.index == s.index and ob.meta.vocabulary not in ("", self.vocabulary):
            self.vocabulary = ob.meta.vocabulary
            self._check_vetoes()
        self.inbox += [a.meta for a in inputs.get("vlm_answers") or []]
        if s.index != self.episode:
            self._report()
            self.episode = s.index
        if self.ctx.params.per_frame:
            return self._per_frame(inputs, s, now_s)
        view = self._view(inputs, s, now_s)
        self.policy.expire(now_s)
        return self._decide(view, s, None, 0)

    def _take_answers(self) -> list[m.VlmAnswerMeta]:
        """The answers to fold now; a synonyms proposal is held until the detector's vocabulary is known
        (it is ranked in it)."""
        answers, self.inbox = self.inbox, []
        self.inbox = [a for a in answers if a.kind == "synonyms" and self.rankers and not self.vocabulary]
        return [a for a in answers if a not in self.inbox]

    def _view(self, inputs: Inputs, s: m.StateMeta, now_s: float) -> View:
        fr, ob, nav, state = inputs["frontiers"], inputs["objects"], inputs["nav_status"], inputs["state"]
        frontiers = []
        if fr is not None and fr.meta.index == s.index:
            frontiers = [tuple(p) for p in np.asarray(fr.arrays["waypoints"])[: fr.meta.n].tolist()]
        objects, labels = [], []
        if ob is not None and ob.meta.index == s.index:
            objects, labels = ob.meta.objects, ob.meta.target_labels
        x, z, yaw, _ = (float(v) for v in state.arrays["pose"])
        ls = inputs.get("look_scores")
        looks = {o.id: o for o in ls.meta.objects} if ls is not None and ls.meta.index == s.index else {}
        return View(now_s, s.index, s.category, (x, z, yaw), frontiers, objects, labels,
                    nav.meta if nav is not None and nav.meta.index == s.index else None, self._take_answers(),
                    looks)

    def _per_frame(self, inputs: Inputs, s: m.StateMeta, now_s: float) -> Outputs | None:
        """One decision per new mapper frame; while blocked, wait for its questions' answers."""
        ob, fr = inputs["objects"], inputs["frontiers"]
        new_frame = ob is not None and ob.meta.index == s.index and (ob.meta.index, ob.frame_id) != self.frame_key
        if self.waiting is not None and not (new_frame and ob.meta.index != self.waiting.view.index):
            self.policy.expire(now_s)
            if self.ctx_ns > self.waiting.until_ns:  # no answer will come (on the VLM's clock): forget them
                for i in self.waiting.ids:
                    self.policy.pending.pop(i, None)
            answered = {a.id for a in self.inbox}
            if any(i in self.policy.pending and i not in answered for i in self.waiting.ids):
                return None  # the robot stands still: the loop is waiting for the VLM
            w, self.waiting = self.waiting, None
            self.wait_s += (self.ctx_ns - w.since_ns) / 1e9
            view = dataclasses.replace(w.view, now_s=now_s, answers=self._take_answers())
            return self._decide(view, s, w.frame_id, w.rounds + 1)
        self.waiting = None  # (a new episode's frame: the old loop is void)
        if not new_frame:
            return None
        self.frame_key = (ob.meta.index, ob.frame_id)
        self.frames += 1
        if fr is None or fr.frame_id != ob.frame_id or fr.meta.index != ob.meta.index:
            self.mismatches += 1
        view = self._view(inputs, s, now_s)
        self.policy.expire(now_s)
        return self._decide(view, s, ob.frame_id, 1)

    def _decide(self, view: View, s: m.StateMeta, frame_id: int | None, rounds: int) -> Outputs | None:
        """One tick of the policy; its goal published (stamped with the frame decided on), unless a
        blocking decision asked the VLM: then it waits."""
        decision = self.policy.tick(view)
        wait = (self.ctx.params.blocking and self.has_vlm and bool(decision.requests) and rounds < MAX_ROUNDS
                and frame_id is not None)
        out: Outputs = {} if wait else {"goal": Out({}, decision.goal, frame_id=frame_id)}
        if self.has_vlm and decision.requests:
            self.sent.update(r.kind for r in decision.requests)
            out["vlm_requests"] = [self._request(r, s, view) for r in decision.requests]
        if decision.queries is not None and "queries" in self.ctx.channels:
            out["queries"] = Out({}, m.QueriesMeta(index=s.index, episode=s.episode, labels=decision.queries))
        for rec in decision.records:
            if rec["kind"] in IGNORED:
                self.ignored[rec["kind"]] += 1
            self._write(rec)
        if wait:
            assert frame_id is not None
            ids = [r.id for r in decision.requests]
            last = max(r.deadline_s for r in decision.requests) + self.policy.cfg.answer_grace_s
            self.waiting = Waiting(dataclasses.replace(view, answers=[]), frame_id, ids, rounds, self.ctx_ns,
                                   self._deadline_ns(last, view.now_s))
            self._write({"t": round(view.now_s, 3), "index": view.index, "phase": self.policy.phase, "kind": "wait",
                         "reason": f"blocking on {len(ids)} VLM answers", "requests": ids, "frame": frame_id})
        return out

    def _request(self, r: Request, s: m.StateMeta, view: View) -> Out:
        """One request message: the policy's question, and its picture when the ring carries pictures."""
        pic, image = self._picture(r) if self.picture_shape is not None else (None, None)
        meta = m.VlmRequestMeta(id=r.id, kind=r.kind, index=s.index, target=s.category, text=r.text,
                                candidates=r.candidates, points=r.points, competing=r.competing, image=image,
                                deadline_ns=self._deadline_ns(r.deadline_s, view.now_s))
        if self.picture_shape is None:
            return Out({}, meta)
        if pic is not None:
            self.pictures[r.kind] += 1
        return Out({"image": self.blank if pic is None else into(self.picture_shape, pic)}, meta)

    def _picture(self, r: Request) -> tuple[np.ndarray | None, m.VlmImage | None]:
        """verify: the object's best view (its row of this step's objects message) with the box in red;
        choose: a numbered panel per candidate frontier, from the objects message's looks."""
        ob = self.objects_in
        h, w = self.picture_shape[:2]
        if r.kind == "choose" and ob is not None and "looks" in ob.arrays and ob.meta.looks and r.points:
            return choose_picture(r.points, ob.meta.looks, np.asarray(ob.arrays["looks"]), h, w)
        if r.kind != "verify" or r.object_id is None or ob is None or "views" not in ob.arrays:
            return None, None
        o = next((o for o in ob.meta.objects if o.id == r.object_id), None)
        bv = o.best_view if o is not None else None
        if bv is None or not 0 <= bv.row < len(ob.arrays["views"]):
            return None, None
        return verify_picture(np.asarray(ob.arrays["views"][bv.row]), bv.box, bv.frame_id, h, w)

    def _deadline_ns(self, deadline_s: float, now_s: float) -> int:
        """A deadline of the policy's clock on the context's (the VLM stage's), the same time from now."""
        return self.ctx_ns + int((deadline_s - now_s) * 1e9)

    def _write(self, rec: dict) -> None:
        if self.log is None:
            self.records.append(rec)
            return
        self.log.write(json.dumps(rec) + "\n")
        self.log.flush()

    def _report(self) -> None:
        """The episode's figures that only the planner knows."""
        if self.episode is not None:
            loop = ({"planner_frames": self.frames, "planner_frame_mismatches": self.mismatches,
                     "planner_wait_s": round(self.wait_s, 3)} if self.ctx.params.per_frame else {})
            self.ctx.write_record("episodes", self.episode, {"planner_requests": dict(self.sent),
                                                             "planner_pictures": dict(self.pictures),
                                                             "planner_ignored": dict(self.ignored), **loop})
        self.sent, self.ignored, self.pictures = Counter(), Counter(), Counter()
        self.frames = self.mismatches = 0
        self.wait_s = 0.0

    def teardown(self) -> None:
        self._report()
        if self.log is not None:
            self.log.close()
            self.log = None
