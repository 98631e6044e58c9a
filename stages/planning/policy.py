"""RTNav's decision logic (seed paper sec. III-IV), without the runtime.

One `tick(view)` per decision-loop step (~10-20 Hz): it never waits for the VLM. Slow questions go
out as requests and their answers fold in whenever they arrive; meanwhile the fast fallbacks
decide. The phases of an episode (`state.Phase`; each has its own state, made on entering it):

- synonyms (beside the spin, when the planner has a `ranker`): the VLM proposes up to two aliases
  of the target, the ranker (MiniLM, `synonyms.py`) picks the detector's labels nearest to them, the
  VLM confirms which of those name the target, and the confirmed labels go to the detector as
  extra queries (`Decision.queries`);
- spin: turn in place once around (12 x 30 deg) to see the room;
- explore: follow a frontier; a new one is chosen only when a replan is needed (reached, gone,
  unreachable), by the fallback score (distance - 1.5 x heading alignment) at once and by the VLM
  when it answers (`ask_choose`; off: the score alone); frontiers that failed twice within 1 m are banned;
- verify (beside every phase): each candidate of the target's labels goes to the VLM once it is
  confirmed (or, with the `detector` verifier, VLFM's shape, is accepted at once when its detector
  score reaches `min_score`: no VLM; with the `look` verifier, the CPU stand-in for the VLM looking
  at the crop, it is judged by the looker stage's score of its views, `View.look_scores`: accepted
  at `accept` or more, a rejection at `reject` or less, undecided between, waiting for a better view;
  `both`: the look first, and a candidate the look accepts goes to the VLM, which decides); accepted
  above the backend's threshold, rejected (confidently, p_yes <= 0.5) three
  times means blacklisted; a target accepted from 3 m or more is provisional until verified again
  within 3 m; an error answer is asked again 2 s later, and after 3 of them the object is left
  undecided (never asked again in the episode, neither accepted nor blacklisted);
- approach: the accepted target's goal point; stop within `stop_radius_m` of it, or when stalled
  near it; no path to it, or no progress towards it (< 0.15 m in 20 s, farther than the stall
  radius), gives it up and explores on (it gets one more approach once nothing is left to explore);
  a target the object graph merges into another object of its labels goes on as that object;
- watchdogs: no progress (< 0.15 m in 20 s) and oscillation (`oscillation.py`: 6 of the last 8
  turns are left/right flips, for 5 s, going nowhere) ban the frontier; no frontier for 5 s spins again
  and lifts the bans (the paper clears the explored area), and a second time with none means the
  reachable space is explored: stop (end reason `explored`).

Every decision is returned as a record (time, kind, reason, inputs) for `decisions.jsonl`; a
phase change is recorded by the one function that makes it (`_enter`), with `phase` the phase
entered and `from` the one left.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from pipeline.choice import Choice
from stages.common import messages as m
from stages.common.categories import CATEGORIES
from stages.common.robot import heading_to, wrap
from stages.planning.oscillation import OscillationConfig, OscillationWatchdog
from stages.planning.questions import verify_question
from stages.planning.state import (
    Approaching,
    Exploring,
    FrontierFailure,
    GiveUp,
    Phase,
    PhaseState,
    Point,
    ProgressWatchdog,
    Spinning,
    Stopped,
    Target,
    Verdict,
    dist,
)
from stages.verify.messages import LookScore


class VlmVerifier(BaseModel):
    """`verifier: {name: vlm}`: each confirmed candidate is a `verify` question to the VLM (RTNav's)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Literal["vlm"] = "vlm"


class DetectorVerifier(BaseModel):
    """`verifier: {name: detector, min_score: S}`: the detector alone verifies (VLFM's shape): a
    confirmed candidate (the object graph's views) whose best detector score reaches `min_score` is
    accepted at once; below it, it waits for a better view (never a rejection: nothing said no)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Literal["detector"] = "detector"
    min_score: float = Field(default=0.0, ge=0, le=1)  # 0: the detector's own threshold decides
    # a target category's own threshold where the calibration had enough of its candidates
    # (`python -m stages.planning.calibrate --per-category`); the others use min_score
    by_category: dict[str, Annotated[float, Field(ge=0, le=1)]] = Field(default_factory=dict)
    # a target category's confusers: a candidate whose other labels (the object graph's votes) include
    # one is not accepted, whatever its score (`calibrate --per-category`: labels that mark false
    # candidates on `val`, e.g. a toilet also seen as a sink); as the target, it is dropped
    veto: dict[str, list[str]] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _known_categories(self) -> DetectorVerifier:
        for name in ("by_category", "veto"):
            unknown = sorted(set(getattr(self, name)) - set(CATEGORIES))
            if unknown:
                raise ValueError(f"{name}: unknown categories {', '.join(unknown)} (known: {', '.join(CATEGORIES)})")
        return self

    def threshold(self, category: str) -> float:
        return self.by_category.get(category, self.min_score)

    def veto_labels_outside(self, vocabulary: Sequence[str]) -> list[str]:
        """The veto labels a detector reporting in `vocabulary` never gives (a typo, or another
        detector's label): vetoes that can never apply."""
        return sorted({lab for labs in self.veto.values() for lab in labs} - set(vocabulary))

    def vetoed_by(self, category: str, other_labels: Sequence[str]) -> str | None:
        """The first of the candidate's other labels that vetoes `category`, or None."""
        vetoes = self.veto.get(category, ())
        return next((lab for lab in other_labels if lab in vetoes), None)


class LookVerifier(BaseModel):
    """`verifier: {name: look, accept: A, reject: R}`: the look (stages.verify.look: the detector's
    second, closer look at the candidate's best views, the CPU STAND-IN for the VLM looking at the
    crop) verifies: a confirmed candidate whose look score (across its views) reaches `accept` is
    accepted; one at or under `reject` is a rejection (counted as the VLM's, `blacklist_after` of
    them blacklist it); between, undecided: it waits for a new view to be looked at."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Literal["look"] = "look"
    # calibrated (`python -m stages.planning.calibrate`, 226 candidates of 30 val scenes, expand 0.5):
    # accept 0.177 is precision 0.90 [0.85, 0.94] at recall 0.79; at or under 0.02 are 0 of 179 true
    # objects and 1 of 47 false ones (a rejection is rare: the look mostly accepts or waits). Scored on
    # one best view per object; the agent takes the max over up to 8: precision there is at most this
    accept: float = Field(default=0.177, ge=0, le=1)
    reject: float = Field(default=0.02, ge=0, le=1)

    @model_validator(mode="after")
    def _reject_under_accept(self) -> LookVerifier:
        if self.reject >= self.accept:
            raise ValueError(f"reject ({self.reject}) must be under accept ({self.accept})")
        return self


class BothVerifier(LookVerifier):
    """`verifier: {name: both, accept: A, reject: R}`: the look, then the VLM in turn: a look rejection
    counts as a rejection, a look acceptance sends the candidate to the VLM's verify, which decides."""

    name: Literal["both"] = "both"  # type: ignore[assignment]


class PolicyConfig(BaseModel):
    """Every number the policy decides by; the planner stage's `policy` param."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    accept_p_yes: float = Field(default=0.9, ge=0, le=1)  # the paper's, for a large VLM; set per backend
    reject_p_yes: float = Field(default=0.5, ge=0, le=1)  # a rejection at or below this counts against it
    blacklist_after: int = Field(default=3, ge=1)
    provisional_m: float = Field(default=3.0, ge=0)  # accepted from this far or more: verify again within it
    reask_closer_m: float = Field(default=1.0, ge=0)  # the same evidence is asked about again only this much closer
    verify_retry_s: float = Field(default=2.0, ge=0)  # an unanswered verification is asked again after this
    verify_failures_max: int = Field(default=3, ge=1)  # error answers about one object before it is left undecided
    spin_rad: float = Field(default=2 * math.pi, gt=0)  # 12 x 30 deg
    max_spins: int = Field(default=2, ge=1)  # looks around (the first included) before `explored`
    keep_frontier_m: float = Field(default=0.5, ge=0)  # the current frontier survives a new list within this
    reached_m: float = Field(default=0.5, gt=0)
    ban_after: int = Field(default=2, ge=1)  # failures of a frontier within ban_radius_m
    ban_radius_m: float = Field(default=1.0, ge=0)
    heading_weight: float = 1.5
    context_radius_m: float = Field(default=2.0, ge=0)  # objects this near are named in a question
    ahead_deg: float = Field(default=30.0, ge=0, le=180)  # a frontier's direction in words: ahead within this,
    behind_deg: float = Field(default=135.0, ge=0, le=180)  # behind beyond this, left or right between
    # from the target's goal point (its surface): view points lie within 1 m of the object; chosen on val_mini
    stop_radius_m: float = Field(default=0.5, gt=0)
    stall_radius_m: float = Field(default=1.2, gt=0)
    stall_s: float = Field(default=5.0, ge=0)  # within stall_radius_m and no nearer by stall_progress_m this long
    stall_progress_m: float = Field(default=0.1, gt=0)
    goal_moved_m: float = Field(default=0.2, ge=0)  # a target's goal point moving farther is a new goal
    progress_m: float = Field(default=0.15, gt=0)
    progress_s: float = Field(default=20.0, gt=0)
    oscillation: OscillationConfig = OscillationConfig()
    no_frontier_s: float = Field(default=5.0, ge=0)
    verify_deadline_s: float = Field(default=8.0, gt=0)
    choose_deadline_s: float = Field(default=4.0, gt=0)
    max_choices: int = Field(default=8, ge=2)
    synonyms_deadline_s: float = Field(default=10.0, gt=0)
    answer_grace_s: float = Field(default=2.0, ge=0)  # a request is forgotten this long after its deadline
    verifier: Choice(VlmVerifier, DetectorVerifier, LookVerifier, BothVerifier) = VlmVerifier()  # who accepts
    ask_choose: bool = True  # ask the VLM to choose the next frontier (False: the fallback score alone)


@dataclass
class View:
    """What the planner knows at one tick."""

    now_s: float
    index: int
    category: str
    pose: tuple[float, float, float]  # x, z, yaw
    frontiers: list[Point]
    objects: list[m.MapObject]
    target_labels: list[str]
    nav: m.NavStatusMeta | None
    answers: list[m.VlmAnswerMeta] = field(default_factory=list)
    look_scores: dict[int, LookScore] = field(default_factory=dict)  # object id -> the looker's result


@dataclass
class Request:
    id: int
    kind: str
    candidates: list[str]
    points: list[Point]
    deadline_s: float
    text: str = ""
    object_id: int | None = None  # verify: which object
    distance_m: float = 0.0  # verify: how far the robot was
    competing: list[str] = field(default_factory=list)  # verify: what else it may be (its other votes, its neighbours)


@dataclass
class Decision:
    goal: m.GoalMeta
    requests: list[Request]
    records: list[dict[str, Any]]
    queries: list[str] | None = None  # set: the detector labels confirmed as the target's synonyms


# aliases -> the detector labels nearest to them (best first), for the VLM to confirm
Ranker = Callable[[list[str]], list[str]]
Records = list[dict[str, Any]]


class RtnavPolicy:
    def __init__(self, cfg: PolicyConfig | None = None, ranker: Ranker | None = None):
        self.ranker = ranker
        self.cfg = cfg or PolicyConfig()
        self.index: int | None = None
        self.pending: dict[int, Request] = {}  # request id -> what it asked
        self.next_id = 0  # request ids stay unique over the run, so a late answer is never misread

    # ---- episode state ---------------------------------------------------------------------------
    def _reset(self, view: View) -> None:
        self.index = view.index
        self.state: PhaseState = Spinning(view.pose[2])
        self.spins = 1
        self.goal_id = 0
        self.goal = m.GoalMeta(index=view.index, id=0, kind="spin", reason="start: look around")
        self.failures: list[Point] = []
        self.banned: list[Point] = []
        self.pending.clear()
        self.verdicts: dict[int, Verdict] = {}  # object id -> what was concluded about it
        self.accepted: Target | None = None
        self.nav_seen: tuple[int, str] | None = None
        self.queries_out: list[str] | None = None
        self.looked: dict[tuple[int, str], int] = {}  # (object id, label) -> the look's views already folded
        self.recheck_since: dict[int, float] = {}  # look: a provisional target within provisional_m since
        self.vetoed: set[int] = set()  # detector verifier: objects a confuser label vetoed (recorded once)
        self.waiting: list[int] = []  # objects accepted while another was the target, in order

    @property
    def phase(self) -> Phase:
        return self.state.phase

    @property
    def stopped(self) -> bool:
        return self.state.phase is Phase.STOPPED

    @property
    def target(self) -> m.MapObject | None:
        return self.accepted.obj if self.accepted is not None else None

    @property
    def target_provisional(self) -> bool:
        return self.accepted is not None and self.accepted.provisional

    @property
    def choose_pending(self) -> bool:
        return any(r.kind == "choose" for r in self.pending.values())

    def _record(self, out: Records, view: View, kind: str, reason: str, **inputs: Any) -> None:
        out.append({"t": round(view.now_s, 3), "index": view.index, "phase": self.phase, "kind": kind,
                    "reason": reason, **inputs})

    def _enter(self, out: Records, view: View, state: PhaseState, kind: str, reason: str, **inputs: Any) -> None:
        """The one way to change phase: the new phase's fresh state, and the decision recorded."""
        left, self.state = self.phase, state
        self._record(out, view, kind, reason, **{"from": left}, **inputs)

    def _watchdog(self, view: View) -> ProgressWatchdog:
        return ProgressWatchdog(view.now_s, view.pose[:2], self.cfg.progress_m, self.cfg.progress_s)

    def _explore_state(self, view: View, no_frontier_since: float | None = None) -> Exploring:
        return Exploring(self._watchdog(view), OscillationWatchdog(self.cfg.oscillation),
                         no_frontier_since=no_frontier_since)

    def _set_goal(self, view: View, kind: str, reason: str, point: Point | None = None,
                  tolerance: float = 0.1) -> None:
        self.goal_id += 1
        x, z = point if point is not None else (0.0, 0.0)
        self.goal = m.GoalMeta(index=view.index, id=self.goal_id, kind=kind, x=x, z=z, tolerance_m=tolerance,
                               reason=reason)

    def _verdict(self, oid: int) -> Verdict:
        return self.verdicts.setdefault(oid, Verdict())

    # ---- the loop ----------------------------------------------------------------------------------
    def tick(self, view: View) -> Decision:
        records: Records = []
        requests: list[Request] = []
        if view.index != self.index:
            self._reset(view)
            self._record(records, view, "episode", "new episode: spin", category=view.category)
            if self.ranker is not None:
                self._ask(requests, "synonyms", [], [], view.now_s + self.cfg.synonyms_deadline_s)
                self._record(records, view, "synonyms", "ask the VLM for aliases of the target")
        if self.stopped:
            return Decision(self.goal, requests, records)
        if view.nav is not None and (view.nav.goal_id, view.nav.state) != self.nav_seen:
            self.nav_seen = (view.nav.goal_id, view.nav.state)
            self._record(records, view, "nav", view.nav.state, goal=view.nav.goal_id, pose=[round(v, 2) for v in
                                                                                           view.pose])
        self.queries_out = None
        self._fold_answers(view, requests, records)
        self._verify_candidates(view, requests, records)
        if isinstance(self.state, Spinning):
            self._spin(view, self.state, records)
        if isinstance(self.state, Exploring) and self.accepted is None:
            self._take_waiting(view, records)
        if isinstance(self.state, Exploring) and self.accepted is not None:
            self._enter(records, view, Approaching(self._watchdog(view)), "approach", "target accepted",
                        object=self.accepted.obj.id, label=self.accepted.obj.label,
                        provisional=self.accepted.provisional)
        if isinstance(self.state, Approaching):
            self._approach(view, self.state, records)
        elif isinstance(self.state, Exploring):
            self._explore(view, self.state, requests, records)
        return Decision(self.goal, requests, records, self.queries_out)

    def _spin(self, view: View, spin: Spinning, records: Records) -> None:
        yaw = view.pose[2]
        spin.turned += abs(wrap(yaw - spin.last_yaw))
        spin.last_yaw = yaw
        if self.goal.kind != "spin":
            self._set_goal(view, "spin", "look around")
        if spin.turned >= self.cfg.spin_rad:
            self._enter(records, view, self._explore_state(view, spin.no_frontier_since), "spin_done",
                        f"turned {math.degrees(spin.turned):.0f} deg")

    # ---- exploring ---------------------------------------------------------------------------------
    def _usable(self, frontiers: list[Point]) -> list[Point]:
        return [f for f in frontiers if all(dist(f, b) > self.cfg.ban_radius_m for b in self.banned)]

    def _fallback(self, view: View, frontiers: list[Point]) -> Point:
        x, z, yaw = view.pose

        def score(f: Point) -> float:
            d = dist((x, z), f)
            align = math.cos(wrap(heading_to(f[0] - x, f[1] - z) - yaw))
            return d - self.cfg.heading_weight * align

        return min(frontiers, key=score)

    def _fail_frontier(self, view: View, ex: Exploring, records: Records, why: FrontierFailure) -> None:
        f = ex.frontier
        if f is None:
            return
        self.failures.append(f)
        near = sum(dist(f, g) <= self.cfg.ban_radius_m for g in self.failures)
        if near >= self.cfg.ban_after or why.bans_at_once:
            self.banned.append(f)
            self._record(records, view, "ban", why.value, frontier=list(f), failures=near)
        else:
            self._record(records, view, "fail", why.value, frontier=list(f), failures=near)
        ex.frontier = None

    def _explore(self, view: View, ex: Exploring, requests: list[Request], records: Records) -> None:
        cfg = self.cfg
        usable = self._usable(view.frontiers)
        pos = view.pose[:2]
        nav = view.nav
        if ex.frontier is not None:
            if nav is not None and nav.goal_id == self.goal.id and nav.state == "unreachable":
                self._fail_frontier(view, ex, records, FrontierFailure.UNREACHABLE)
            elif dist(pos, ex.frontier) <= cfg.reached_m or (nav is not None and nav.goal_id == self.goal.id
                                                              and nav.state == "arrived"):
                self._record(records, view, "reached", "frontier reached", frontier=list(ex.frontier))
                ex.frontier = None
            elif not any(dist(ex.frontier, f) <= cfg.keep_frontier_m for f in usable):
                self._record(records, view, "gone", "frontier no longer on the map", frontier=list(ex.frontier))
                ex.frontier = None
        if ex.oscillation.update(view.now_s, *view.pose) and ex.frontier is not None:
            self._fail_frontier(view, ex, records, FrontierFailure.OSCILLATION)
        if ex.progress.stalled(view.now_s, pos) and ex.frontier is not None:
            self._fail_frontier(view, ex, records, FrontierFailure.NO_PROGRESS)
            ex.progress.restart(view.now_s, pos)
        usable = self._usable(view.frontiers)  # again: a frontier may have been banned just now
        if not usable:
            ex.no_frontier_since = ex.no_frontier_since if ex.no_frontier_since is not None else view.now_s
            if view.now_s - ex.no_frontier_since >= cfg.no_frontier_s:
                if self.spins >= cfg.max_spins:
                    if not self._retry_target(view, records):
                        self._stop(view, records, "explored", "no reachable frontier left after spinning again")
                else:
                    self.spins += 1
                    self.banned, self.failures = [], []  # a fresh look: every frontier gets another chance
                    self._enter(records, view, Spinning(view.pose[2], no_frontier_since=ex.no_frontier_since),
                                "spin", f"no frontier for {cfg.no_frontier_s:.0f} s: look around again, bans lifted")
            elif self.goal.kind != "idle" and ex.frontier is None:
                self._set_goal(view, "idle", "no frontier yet")
            return
        ex.no_frontier_since = None
        if ex.frontier is None:
            ex.frontier = self._fallback(view, usable)
            self._set_goal(view, "point", f"fallback: distance - {cfg.heading_weight:g} x heading", ex.frontier,
                           cfg.reached_m / 2)
            self._record(records, view, "frontier", "fallback", frontier=list(ex.frontier), candidates=len(usable))
            if cfg.ask_choose and len(usable) > 1 and not self.choose_pending:
                cands = sorted(usable, key=lambda f: dist(pos, f))[: cfg.max_choices]
                self._ask(requests, "choose", [self._describe_frontier(view, f) for f in cands], cands,
                          view.now_s + cfg.choose_deadline_s)

    def _nearby_labels(self, view: View, at: Point, exclude: int | None = None) -> list[str]:
        return sorted({o.label for o in view.objects if o.id != exclude
                       and dist((o.centroid[0], o.centroid[2]), at) < self.cfg.context_radius_m})

    def _describe_frontier(self, view: View, f: Point) -> str:
        x, z, yaw = view.pose
        near = self._nearby_labels(view, f)
        side = wrap(heading_to(f[0] - x, f[1] - z) - yaw)
        where = "ahead" if abs(side) < math.radians(self.cfg.ahead_deg) else ("to the left" if side > 0
                                                                              else "to the right")
        if abs(side) > math.radians(self.cfg.behind_deg):
            where = "behind"
        seen = f", near {', '.join(near)}" if near else ", nothing recognised near it"
        return f"an unexplored opening {dist((x, z), f):.1f} m {where}{seen}"

    # ---- verifying and approaching ---------------------------------------------------------------
    def _candidates(self, view: View) -> list[m.MapObject]:
        labels = set(view.target_labels)
        return [o for o in view.objects if o.label in labels and not o.blacklisted and o.goal is not None]

    def _verify_candidates(self, view: View, requests: list[Request], records: Records) -> None:
        cfg = self.cfg
        pos = view.pose[:2]
        asked = {r.object_id for r in self.pending.values() if r.kind == "verify"}
        for o in self._candidates(view):
            v = self._verdict(o.id)
            if o.id in asked or v.rejections >= cfg.blacklist_after or view.now_s < v.retry_at:
                continue
            d = dist(pos, o.goal)
            recheck = (self.target is not None and self.target.id == o.id and self.target_provisional
                       and d < cfg.provisional_m and v.asked_m >= cfg.provisional_m)
            if v.accepted_at_m is not None and not recheck:
                continue
            if not (o.confirmed or recheck):
                continue
            if isinstance(cfg.verifier, DetectorVerifier):
                self._judge_by_score(view, o, d, cfg.verifier, records)
                continue
            if isinstance(cfg.verifier, LookVerifier) and not self._judge_by_look(view, o, d, recheck, records):
                continue  # decided by the look, or waiting for it; `both`: passed on to the VLM below
            # the same question to a model at temperature 0 gets the same answer: ask again only
            # with more evidence (new views) or from much closer
            if not recheck and v.asked_views and o.n_views <= v.asked_views and d > v.asked_m - cfg.reask_closer_m:
                continue
            v.asked_views, v.asked_m = o.n_views, d
            others = self._nearby_labels(view, (o.centroid[0], o.centroid[2]), exclude=o.id)
            desc, competing = verify_question(o.label, o.score, o.n_views, d, others, o.other_labels,
                                              set(view.target_labels))
            # the point says which object is meant (the oracle stand-in judges it): the object itself,
            # not its goal, which is the edge nearest the robot
            self._ask(requests, "verify", [desc], [o.core or o.goal], view.now_s + cfg.verify_deadline_s,
                      object_id=o.id, distance_m=d, competing=competing)
            asked.add(o.id)
            self._record(records, view, "verify", f"recheck within {cfg.provisional_m:g} m" if recheck
                         else "candidate confirmed", object=o.id, label=o.label, distance_m=round(d, 2))

    def _fold_answers(self, view: View, requests: list[Request], records: Records) -> None:
        for a in view.answers:
            req = self.pending.pop(a.id, None)
            if req is None or a.index != view.index:
                continue
            if req.kind == "synonyms":
                self._fold_synonyms(view, req, a, requests, records)
            elif req.kind == "choose":
                self._fold_choice(view, req, a, records)
            elif req.kind == "verify":
                self._fold_verdict(view, req, a, records)

    def _fold_synonyms(self, view: View, req: Request, a: m.VlmAnswerMeta, requests: list[Request],
                       records: Records) -> None:
        if a.error is not None:  # no synonyms then: the detector keeps its own matching of the name
            self._record(records, view, "synonyms_ignored", a.error, request=a.id)
            return
        if not req.candidates:  # the proposal: rank the detector's labels against it, then confirm
            assert self.ranker is not None
            ranked = [lab for lab in self.ranker(a.synonyms) if lab not in view.target_labels]
            self._record(records, view, "synonyms", "proposed", aliases=a.synonyms, ranked=ranked)
            if ranked:
                self._ask(requests, "synonyms", ranked, [], view.now_s + self.cfg.synonyms_deadline_s)
            return
        self.queries_out = list(a.synonyms)
        self._record(records, view, "synonyms", "confirmed", labels=a.synonyms, candidates=req.candidates,
                     probs=a.probs)

    def _fold_choice(self, view: View, req: Request, a: m.VlmAnswerMeta, records: Records) -> None:
        if a.error is not None or a.choice is None or not 0 <= a.choice < len(req.points):
            self._record(records, view, "choice_ignored", a.error or "no choice", request=a.id)
            return
        chosen = req.points[a.choice]
        usable = self._usable(view.frontiers)
        ex = self.state
        if not isinstance(ex, Exploring) or not any(dist(chosen, f) <= self.cfg.keep_frontier_m for f in usable):
            self._record(records, view, "choice_stale", "the chosen frontier is gone", request=a.id)
            return
        if ex.frontier is None or dist(chosen, ex.frontier) > self.cfg.keep_frontier_m:
            ex.frontier = chosen
            self._set_goal(view, "point", "VLM choice", chosen, self.cfg.reached_m / 2)
        self._record(records, view, "frontier", "VLM choice", frontier=list(chosen), probs=a.probs,
                     latency_ms=a.latency_ms)

    def _fold_verdict(self, view: View, req: Request, a: m.VlmAnswerMeta, records: Records) -> None:
        oid = req.object_id
        assert oid is not None
        keep = self._keeper(view, oid)
        if keep is not None:  # asked about an object merged away since: the answer is about the one it became
            if self.target is not None and self.target.id == oid:
                self._follow_merge(view, records)
            oid = keep.id
        v = self._verdict(oid)
        if a.error is not None or a.p_yes is None:  # never read as yes: asked again a little later, or given up
            v.failures += 1
            why = a.error or "no p_yes"
            self._record(records, view, "verdict_ignored", why, object=oid, failures=v.failures)
            if v.failures < self.cfg.verify_failures_max:
                # as if not asked (a recheck up close included): again after verify_retry_s
                v.asked_views, v.asked_m, v.retry_at = 0, math.inf, view.now_s + self.cfg.verify_retry_s
                return
            # undecided: never asked again this episode, neither accepted nor blacklisted
            v.retry_at, v.accepted_at_m = math.inf, None
            given_up = dict(object=oid, failures=v.failures)
            if self.target is not None and self.target.id == oid:  # a provisional target never confirmed up close
                self.accepted = None
                self._enter(records, view, self._explore_state(view), "verify_given_up", why, **given_up)
            else:
                self._record(records, view, "verify_given_up", why, **given_up)
            return
        obj = next((o for o in view.objects if o.id == oid), None)
        if a.p_yes >= self.cfg.accept_p_yes and obj is not None:
            self._accept(view, obj, req.distance_m, records, f"p_yes {a.p_yes:.2f}", p_yes=a.p_yes,
                         point=list(req.points[0]))
            return
        if a.p_yes <= self.cfg.reject_p_yes:
            v.rejections += 1
        v.accepted_at_m = None  # an acceptance this answer withdraws: a candidate again, up to blacklist_after
        reject = dict(object=oid, rejections=v.rejections, p_yes=a.p_yes, point=list(req.points[0]))
        if self.target is not None and self.target.id == oid:
            # a provisional target not confirmed up close: back to exploring
            self.accepted = None
            self._enter(records, view, self._explore_state(view), "reject", f"p_yes {a.p_yes:.2f}", **reject)
        else:
            self._record(records, view, "reject", f"p_yes {a.p_yes:.2f}", **reject)

    def _accept(self, view: View, obj: m.MapObject, distance_m: float, records: Records, why: str,
                **inputs: Any) -> None:
        """The candidate is the target (provisional when accepted from provisional_m or more)."""
        v = self._verdict(obj.id)
        v.accepted_at_m = distance_m
        provisional = distance_m >= self.cfg.provisional_m
        if self.accepted is None or self.accepted.obj.id == obj.id:
            self.accepted = Target(obj, provisional, obj.label)
        elif obj.id not in self.waiting:  # the target once this one is given up (accepted, never asked again)
            self.waiting.append(obj.id)
        self._record(records, view, "accept", why, object=obj.id, provisional=provisional,
                     distance_m=round(distance_m, 2), **inputs)

    def _take_waiting(self, view: View, records: Records) -> None:
        """No target: the nearest object accepted while another was the target becomes it (without
        this, an object accepted during another's approach was skipped for the rest of the episode:
        it is never asked again once accepted). Still a candidate, neither rejected nor vetoed since."""
        ready = [o for o in self._candidates(view) if o.id in self.waiting and o.id not in self.vetoed
                 and self._verdict(o.id).rejections < self.cfg.blacklist_after
                 and self._verdict(o.id).accepted_at_m is not None]
        if not ready:
            return
        obj = min(ready, key=lambda o: dist(view.pose[:2], o.goal))
        self.waiting.remove(obj.id)
        accepted_at = self._verdict(obj.id).accepted_at_m
        assert accepted_at is not None
        self.accepted = Target(obj, accepted_at >= self.cfg.provisional_m, obj.label)
        self._record(records, view, "accepted_earlier", f"accepted from {accepted_at:.1f} m while another was "
                     "the target", object=obj.id, label=obj.label, provisional=self.accepted.provisional)

    def _judge_by_score(self, view: View, obj: m.MapObject, distance_m: float, verifier: DetectorVerifier,
                        records: Records) -> None:
        """The detector verifier: accepted at once if its score reaches the category's threshold (a
        recheck up close the same); below, nothing (asked again on the next tick, as the score may
        grow). Vetoed (a confuser among its other labels): never accepted; the target, dropped."""
        veto = verifier.vetoed_by(view.category, obj.other_labels)
        if veto is not None:
            if obj.id not in self.vetoed:
                self.vetoed.add(obj.id)
                # threshold beside the score: whether the veto turned away what would have been accepted
                why = dict(object=obj.id, label=obj.label, by=veto, score=round(obj.score, 3),
                           threshold=verifier.threshold(view.category))
                if self.target is not None and self.target.id == obj.id:
                    self.accepted = None
                    self._enter(records, view, self._explore_state(view), "veto", f"also seen as {veto}", **why)
                else:
                    self._record(records, view, "veto", f"also seen as {veto}", **why)
            return
        if obj.score < verifier.threshold(view.category):
            return
        self._verdict(obj.id).asked_m = distance_m  # a provisional target is judged again within provisional_m
        self._accept(view, obj, distance_m, records, f"detector score {obj.score:.2f}", score=obj.score,
                     point=list(obj.goal) if obj.goal is not None else None)

    def _judge_by_look(self, view: View, obj: m.MapObject, distance_m: float, recheck: bool,
                       records: Records) -> bool:
        """The look verifier on one confirmed candidate: a new look result (more views scored than
        folded) is accepted, a rejection, or undecided. `look`: decides, returns False. `both`: True
        when the newest look accepts (the VLM then decides), else False.

        A provisional target within provisional_m waits for a new look result (a view looked at
        since it was accepted: the object's best view changes as it is seen better, from closer);
        if none comes in verify_deadline_s, the newest result is judged again (as the detector
        verifier judges its score again), so a target whose best view never changes is not left
        provisional."""
        cfg = self.cfg.verifier
        assert isinstance(cfg, LookVerifier)
        ls = view.look_scores.get(obj.id)
        if ls is None or ls.label != obj.label:  # not looked at yet (or as another label)
            return False
        both = isinstance(cfg, BothVerifier)
        key = (obj.id, obj.label)  # a relabelled object is looked at afresh (its views counted from 1)
        new = ls.views > self.looked.get(key, 0)
        if not new:
            if both:
                return ls.score >= cfg.accept
            if not recheck:
                return False
            since = self.recheck_since.setdefault(obj.id, view.now_s)
            if view.now_s - since < self.cfg.verify_deadline_s:
                return False
        self.looked[key] = ls.views
        self.recheck_since.pop(obj.id, None)
        s = round(ls.score, 3)
        point = list(obj.goal) if obj.goal is not None else None
        inputs = dict(look_score=s, views=ls.views, point=point)
        if ls.score >= cfg.accept:
            if both:
                self._record(records, view, "look", f"look score {s:.2f}: to the VLM", object=obj.id, **inputs)
                return True
            self._verdict(obj.id).asked_m = distance_m  # a provisional target is judged again within provisional_m
            self._accept(view, obj, distance_m, records, f"look score {s:.2f}", **inputs)
            return False
        v = self._verdict(obj.id)
        if ls.score > cfg.reject:
            self._record(records, view, "look_undecided", f"look score {s:.2f}", object=obj.id, **inputs)
            return False
        v.rejections += 1
        v.accepted_at_m = None  # as the VLM's rejection: a candidate again, up to blacklist_after
        reject = dict(object=obj.id, rejections=v.rejections, **inputs)
        if self.target is not None and self.target.id == obj.id:  # a provisional target: back to exploring
            self.accepted = None
            self._enter(records, view, self._explore_state(view), "reject", f"look score {s:.2f}", **reject)
        else:
            self._record(records, view, "reject", f"look score {s:.2f}", **reject)
        return False

    def _approach(self, view: View, ap: Approaching, records: Records) -> None:
        cfg = self.cfg
        assert self.accepted is not None
        cur = next((o for o in view.objects if o.id == self.accepted.obj.id), None)
        if cur is None:
            cur = self._follow_merge(view, records)
        if cur is None or cur.blacklisted or cur.goal is None:
            lost = self.accepted.obj.id
            self.accepted = None
            self._enter(records, view, self._explore_state(view), "target_lost", "the target left the object graph",
                        object=lost)
            return
        self.accepted.obj = cur
        if self.accepted.provisional and cur.label not in view.target_labels:
            self._drop_relabelled(view, records, cur)
            return
        goal = cur.goal
        d = dist(view.pose[:2], goal)
        if self.goal.kind != "point" or dist((self.goal.x, self.goal.z), goal) > cfg.goal_moved_m:
            self._set_goal(view, "point", f"approach {cur.label}", goal, cfg.stop_radius_m / 2)
            ap.near_since = None  # a new goal point: progress is measured towards it afresh
        if view.nav is not None and view.nav.goal_id == self.goal.id and view.nav.state == "unreachable":
            self._give_up_target(view, records, cur, "target_unreachable", "no path to the target")
            return
        if ap.progress.stalled(view.now_s, view.pose[:2]) and d > cfg.stall_radius_m:
            self._give_up_target(view, records, cur, "target_stuck",
                                 f"no progress towards it in {cfg.progress_s:.0f} s, {d:.1f} m away")
            return
        if self.accepted.provisional:
            return  # the re-verification within provisional_m decides
        labels = dict(label=cur.label, accepted_label=self.accepted.label)  # the stop says both
        if d <= cfg.stop_radius_m:
            self._stop(view, records, "found", f"within {d:.2f} m of the {cur.label}", **labels)
            return
        if d > cfg.stall_radius_m:
            ap.near_since = None
            return
        # progress: nearer the goal, or less of the path to it left (round a corner the robot may
        # first move away from the goal while its path shortens)
        nav = view.nav
        left = nav.remaining_m if nav is not None and nav.goal_id == self.goal.id and nav.state == "following" \
            else math.inf
        p = cfg.stall_progress_m
        if ap.near_since is None or d < ap.near_best_m - p or left < ap.near_best_path_m - p:
            ap.near_since, ap.near_best_m, ap.near_best_path_m = view.now_s, d, left
        elif view.now_s - ap.near_since >= cfg.stall_s:
            self._stop(view, records, "found", f"stalled {d:.2f} m from the {cur.label}", **labels)

    def _keeper(self, view: View, oid: int) -> m.MapObject | None:
        """The object of the target's labels that absorbed object `oid` (the graph merges two objects
        into the lower id), if `oid` is gone from the graph and one did."""
        if any(o.id == oid for o in view.objects):
            return None
        labels = set(view.target_labels)
        return next((o for o in view.objects if oid in o.merged_ids and o.label in labels), None)

    def _follow_merge(self, view: View, records: Records) -> m.MapObject | None:
        """The target merged into another object of its labels: that object is the target now, with
        the target's verdict folded into its own (the acceptance, the nearest it was asked from, the
        rejections of either). Without this a target the object graph merged away was lost and the
        object it became was asked afresh (or never, when that one was rejected before): at 10 frames a
        second two detections of one TV often start two objects that meet later."""
        assert self.accepted is not None
        gone = self.accepted.obj.id
        keep = self._keeper(view, gone)
        if keep is None:
            return None
        old, new = self._verdict(gone), self._verdict(keep.id)
        new.rejections = max(new.rejections, old.rejections)
        if new.rejections >= self.cfg.blacklist_after:
            return None
        if new.accepted_at_m is None:
            new.accepted_at_m = old.accepted_at_m
        new.asked_m = min(new.asked_m, old.asked_m)
        new.asked_views = max(new.asked_views, old.asked_views)
        since = self.recheck_since.pop(gone, None)
        if since is not None:
            self.recheck_since[keep.id] = min(since, self.recheck_since.get(keep.id, since))
        if keep.id in self.waiting:
            self.waiting.remove(keep.id)
        self.accepted = Target(keep, self.accepted.provisional, self.accepted.label)
        self._record(records, view, "target_merged", "the target merged into another object of its labels",
                     object=keep.id, merged=gone, label=keep.label, provisional=self.accepted.provisional)
        return keep

    def _drop_relabelled(self, view: View, records: Records, obj: m.MapObject) -> None:
        """A provisional target the object graph's votes relabelled to none of the target's labels: it
        is no candidate any more, so its check within provisional_m would never come and the approach
        would run into the episode's budget. Back to exploring; its verdict is cleared (neither
        accepted nor rejected), so it is verified afresh if its votes turn back to the target."""
        v = self._verdict(obj.id)
        v.accepted_at_m, v.asked_views, v.asked_m = None, 0, math.inf
        self.looked = {k: n for k, n in self.looked.items() if k[0] != obj.id}  # the look's too
        was = self.accepted.label if self.accepted is not None else ""
        self.accepted = None
        self._enter(records, view, self._explore_state(view), "target_relabelled",
                    f"relabelled {was} -> {obj.label} before its check within {self.cfg.provisional_m:g} m",
                    object=obj.id, label=obj.label, accepted_label=was)

    def _give_up_target(self, view: View, records: Records, obj: m.MapObject, kind: str, why: str) -> None:
        """No way to the target (nav says so, or the robot got nowhere for a while): back to exploring,
        the object counted out as if rejected `blacklist_after` times."""
        v = self._verdict(obj.id)
        v.given_up = GiveUp(v.rejections, self.target_provisional)
        v.rejections = self.cfg.blacklist_after
        self.accepted = None
        self._enter(records, view, self._explore_state(view), kind, why, object=obj.id)

    def _retry_target(self, view: View, records: Records) -> bool:
        """Nothing left to explore: the nearest accepted target that was given up (no path then, or
        no progress) gets one more approach, on the map as it is now, before the episode ends."""
        pos = view.pose[:2]
        given_up = [o for o in self._candidates(view) if (v := self._verdict(o.id)).given_up is not None
                    and not v.retried]
        if not given_up:
            return False
        obj = min(given_up, key=lambda o: dist(pos, o.goal))
        v = self._verdict(obj.id)
        assert v.given_up is not None
        v.retried, v.rejections = True, v.given_up.rejections
        self.accepted = Target(obj, v.given_up.provisional, obj.label)
        self._enter(records, view, Approaching(self._watchdog(view)), "retry_target",
                    "explored: one more approach to a target given up", object=obj.id, label=obj.label)
        return True

    def _stop(self, view: View, records: Records, reason: str, why: str, **inputs: Any) -> None:
        self._set_goal(view, "stop", reason)
        self._enter(records, view, Stopped(reason), "stop", why, end_reason=reason, **inputs)

    # ---- requests ----------------------------------------------------------------------------------
    def _ask(self, requests: list[Request], kind: str, candidates: list[str], points: list[Point],
             deadline_s: float, **kw: Any) -> None:
        req = Request(self.next_id, kind, candidates, points, deadline_s, **kw)
        self.next_id += 1
        self.pending[req.id] = req
        requests.append(req)

    def expire(self, now_s: float) -> None:
        """Forget requests whose answers can no longer come (past their deadline plus a grace)."""
        for rid, req in list(self.pending.items()):
            if now_s > req.deadline_s + self.cfg.answer_grace_s:
                del self.pending[rid]
