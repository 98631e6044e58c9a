"""RTNav's decision logic (seed paper sec. III-IV; ANCHORS sec. 1), without the runtime.

One `tick(view)` per decision-loop step (~20 Hz): it never waits for the VLM. Slow questions go
out as requests and their answers fold in whenever they arrive; meanwhile the fast fallbacks
decide. The phases of an episode:

- synonyms (beside the spin, when the planner has a `ranker`): the VLM proposes up to two aliases
  of the target, the ranker (MiniLM, `synonyms.py`) picks the detector's labels nearest to them, the
  VLM confirms which of those name the target, and the confirmed labels go to the detector as
  extra queries (`Decision.queries`);
- spin: turn in place once around (12 x 30 deg) to see the room;
- explore: follow a frontier; a new one is chosen only when a replan is needed (reached, gone,
  unreachable), by the fallback score (distance - 1.5 x heading alignment) at once and by the VLM
  when it answers; frontiers that failed twice within 1 m are banned;
- verify (beside explore): each candidate of the target's labels goes to the VLM once it is
  confirmed; accepted above the backend's threshold, rejected (confidently, p_yes <= 0.5) three
  times means blacklisted; a target accepted from 3 m or more is provisional until verified again
  within 3 m;
- approach: the accepted target's goal point; stop within `stop_radius_m` of it, or when stalled
  near it; no path to it, or no progress towards it (< 0.15 m in 20 s, farther than the stall
  radius), gives it up and explores on (it gets one more approach once nothing is left to explore);
- watchdogs: no progress (< 0.15 m in 20 s) and oscillation (`oscillation.py`: 6 of the last 8
  turns are left/right flips, for 5 s, going nowhere) ban the frontier; no frontier for 5 s spins again
  and lifts the bans (the paper clears the explored area), and a second time with none means the
  reachable space is explored: stop (end reason `explored`).

Every decision is returned as a record (time, kind, reason, inputs) for `decisions.jsonl`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from stages.common import messages as m
from stages.common.robot import heading_to, wrap
from stages.planning.oscillation import OscillationWatchdog

Point = tuple[float, float]


@dataclass(frozen=True)
class PolicyConfig:
    accept_p_yes: float = 0.9  # the paper's, for a large VLM; set per backend in the graph
    reject_p_yes: float = 0.5  # a rejection at or below this counts against the object
    blacklist_after: int = 3
    provisional_m: float = 3.0  # accepted from this far or more: verify again within it
    spin_rad: float = 2 * math.pi  # 12 x 30 deg
    keep_frontier_m: float = 0.5  # the current frontier survives a new list within this
    reached_m: float = 0.5
    ban_after: int = 2  # failures of a frontier within ban_radius_m
    ban_radius_m: float = 1.0
    heading_weight: float = 1.5
    stop_radius_m: float = 0.5  # from the target's goal point (its surface): view points lie within 1 m of the object
    stall_radius_m: float = 1.2
    stall_s: float = 5.0
    progress_m: float = 0.15
    progress_s: float = 20.0
    no_frontier_s: float = 5.0
    verify_deadline_s: float = 8.0
    choose_deadline_s: float = 4.0
    max_choices: int = 8
    synonyms_deadline_s: float = 10.0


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


@dataclass
class Decision:
    goal: m.GoalMeta
    requests: list[Request]
    records: list[dict[str, Any]]
    queries: list[str] | None = None  # set: the detector labels confirmed as the target's synonyms


# aliases -> the detector labels nearest to them (best first), for the VLM to confirm
Ranker = Callable[[list[str]], list[str]]


def _dist(a: Point, b: Point) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


class RtnavPolicy:
    def __init__(self, cfg: PolicyConfig | None = None, ranker: Ranker | None = None):
        self.ranker = ranker
        self.queries_out: list[str] | None = None
        self.cfg = cfg or PolicyConfig()
        self.index: int | None = None
        self.pending: dict[int, Request] = {}  # request id -> what it asked
        self.next_id = 0  # request ids stay unique over the run, so a late answer is never misread
        self.choose_pending = False

    # ---- episode state ---------------------------------------------------------------------------
    def _reset(self, view: View) -> None:
        self.index = view.index
        self.phase = "spin"
        self.spun = 0.0
        self.last_yaw = view.pose[2]
        self.spins = 1
        self.goal_id = 0
        self.goal = m.GoalMeta(index=view.index, id=0, kind="spin", reason="start: look around")
        self.frontier: Point | None = None
        self.failures: list[Point] = []
        self.banned: list[Point] = []
        self.pending.clear()
        self.choose_pending = False
        self.verdicts: dict[int, dict[str, Any]] = {}  # object id -> rejections, accepted, distance
        self.target: m.MapObject | None = None
        self.target_provisional = False
        self.progress_anchor = (view.now_s, view.pose[:2])
        self.no_frontier_since: float | None = None
        self.near_since: float | None = None
        self.stopped = False
        self.nav_seen: tuple[int, str] | None = None
        self.oscillation = OscillationWatchdog()

    def _record(self, out: list[dict[str, Any]], view: View, kind: str, reason: str, **inputs: Any) -> None:
        out.append({"t": round(view.now_s, 3), "index": view.index, "phase": self.phase, "kind": kind,
                    "reason": reason, **inputs})

    def _set_goal(self, view: View, kind: str, reason: str, point: Point | None = None,
                  tolerance: float = 0.1) -> None:
        self.goal_id += 1
        x, z = point if point is not None else (0.0, 0.0)
        self.goal = m.GoalMeta(index=view.index, id=self.goal_id, kind=kind, x=x, z=z, tolerance_m=tolerance,
                               reason=reason)

    # ---- the loop ----------------------------------------------------------------------------------
    def tick(self, view: View) -> Decision:
        records: list[dict[str, Any]] = []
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
        if self.phase == "spin":
            self._spin(view, records)
        if self.phase == "explore" and self.target is not None:
            self.phase = "approach"
            self.progress_anchor = (view.now_s, view.pose[:2])
            self._record(records, view, "approach", "target accepted", object=self.target.id,
                         label=self.target.label, provisional=self.target_provisional)
        if self.phase == "approach":
            self._approach(view, requests, records)
        elif self.phase == "explore":
            self._explore(view, requests, records)
        return Decision(self.goal, requests, records, self.queries_out)

    def _spin(self, view: View, records: list[dict[str, Any]]) -> None:
        yaw = view.pose[2]
        self.spun += abs(wrap(yaw - self.last_yaw))
        self.last_yaw = yaw
        if self.goal.kind != "spin":
            self._set_goal(view, "spin", "look around")
        if self.spun >= self.cfg.spin_rad:
            self.phase = "explore"
            self.frontier = None
            self.progress_anchor = (view.now_s, view.pose[:2])
            self._record(records, view, "spin_done", f"turned {math.degrees(self.spun):.0f} deg")

    # ---- exploring ---------------------------------------------------------------------------------
    def _usable(self, frontiers: list[Point]) -> list[Point]:
        return [f for f in frontiers if all(_dist(f, b) > self.cfg.ban_radius_m for b in self.banned)]

    def _fallback(self, view: View, frontiers: list[Point]) -> Point:
        x, z, yaw = view.pose

        def score(f: Point) -> float:
            d = _dist((x, z), f)
            align = math.cos(wrap(heading_to(f[0] - x, f[1] - z) - yaw))
            return d - self.cfg.heading_weight * align

        return min(frontiers, key=score)

    def _fail_frontier(self, view: View, records: list[dict[str, Any]], why: str) -> None:
        f = self.frontier
        if f is None:
            return
        self.failures.append(f)
        near = sum(_dist(f, g) <= self.cfg.ban_radius_m for g in self.failures)
        if near >= self.cfg.ban_after or why in ("no progress", "oscillation"):
            self.banned.append(f)
            self._record(records, view, "ban", why, frontier=list(f), failures=near)
        else:
            self._record(records, view, "fail", why, frontier=list(f), failures=near)
        self.frontier = None

    def _explore(self, view: View, requests: list[Request], records: list[dict[str, Any]]) -> None:
        cfg = self.cfg
        usable = self._usable(view.frontiers)
        pos = view.pose[:2]
        nav = view.nav
        if self.frontier is not None:
            if nav is not None and nav.goal_id == self.goal.id and nav.state == "unreachable":
                self._fail_frontier(view, records, "unreachable")
            elif _dist(pos, self.frontier) <= cfg.reached_m or (nav is not None and nav.goal_id == self.goal.id
                                                                 and nav.state == "arrived"):
                self._record(records, view, "reached", "frontier reached", frontier=list(self.frontier))
                self.frontier = None
            elif not any(_dist(self.frontier, f) <= cfg.keep_frontier_m for f in usable):
                self._record(records, view, "gone", "frontier no longer on the map", frontier=list(self.frontier))
                self.frontier = None
        if self.oscillation.update(view.now_s, *view.pose) and self.frontier is not None:
            self._fail_frontier(view, records, "oscillation")
        t0, p0 = self.progress_anchor
        if _dist(pos, p0) >= cfg.progress_m:
            self.progress_anchor = (view.now_s, pos)
        elif view.now_s - t0 >= cfg.progress_s and self.frontier is not None:
            self._fail_frontier(view, records, "no progress")
            self.progress_anchor = (view.now_s, pos)
        usable = self._usable(view.frontiers)  # again: a frontier may have been banned just now
        if not usable:
            self.no_frontier_since = self.no_frontier_since if self.no_frontier_since is not None else view.now_s
            if view.now_s - self.no_frontier_since >= cfg.no_frontier_s:
                if self.spins >= 2:
                    if not self._retry_target(view, records):
                        self._stop(view, records, "explored", "no reachable frontier left after spinning again")
                else:
                    self.spins += 1
                    self.phase, self.spun, self.last_yaw = "spin", 0.0, view.pose[2]
                    self.banned, self.failures = [], []  # a fresh look: every frontier gets another chance
                    self._record(records, view, "spin", "no frontier for 5 s: look around again, bans lifted")
            elif self.goal.kind != "idle" and self.frontier is None:
                self._set_goal(view, "idle", "no frontier yet")
            return
        self.no_frontier_since = None
        if self.frontier is None:
            self.frontier = self._fallback(view, usable)
            self._set_goal(view, "point", "fallback: distance - 1.5 x heading", self.frontier, cfg.reached_m / 2)
            self._record(records, view, "frontier", "fallback", frontier=list(self.frontier), candidates=len(usable))
            if len(usable) > 1 and not self.choose_pending:
                cands = sorted(usable, key=lambda f: _dist(pos, f))[: cfg.max_choices]
                self._ask(requests, "choose", [self._describe_frontier(view, f) for f in cands], cands,
                          view.now_s + cfg.choose_deadline_s)
                self.choose_pending = True

    def _describe_frontier(self, view: View, f: Point) -> str:
        x, z, yaw = view.pose
        near = sorted({o.label for o in view.objects if _dist((o.centroid[0], o.centroid[2]), f) < 2.0})
        side = wrap(heading_to(f[0] - x, f[1] - z) - yaw)
        where = "ahead" if abs(side) < math.radians(30) else ("to the left" if side > 0 else "to the right")
        if abs(side) > math.radians(135):
            where = "behind"
        seen = f", near {', '.join(near)}" if near else ", nothing recognised near it"
        return f"an unexplored opening {_dist((x, z), f):.1f} m {where}{seen}"

    # ---- verifying and approaching ---------------------------------------------------------------
    def _candidates(self, view: View) -> list[m.MapObject]:
        labels = set(view.target_labels)
        return [o for o in view.objects if o.label in labels and not o.blacklisted and o.goal is not None]

    def _verify_candidates(self, view: View, requests: list[Request], records: list[dict[str, Any]]) -> None:
        pos = view.pose[:2]
        asked = {r.object_id for r in self.pending.values() if r.kind == "verify"}
        for o in self._candidates(view):
            v = self._verdict(o.id)
            if o.id in asked or v["rejections"] >= self.cfg.blacklist_after or view.now_s < v["retry_at"]:
                continue
            d = _dist(pos, o.goal)
            recheck = (self.target is not None and self.target.id == o.id and self.target_provisional
                       and d < self.cfg.provisional_m and v["asked_m"] >= self.cfg.provisional_m)
            if v["accepted_at_m"] is not None and not recheck:
                continue
            if not (o.confirmed or recheck):
                continue
            # the same question to a model at temperature 0 gets the same answer: ask again only
            # with more evidence (new views) or from much closer
            if not recheck and v["asked_views"] and o.n_views <= v["asked_views"] and d > v["asked_m"] - 1.0:
                continue
            v["asked_views"], v["asked_m"] = o.n_views, d
            others = sorted({p.label for p in view.objects if p.id != o.id
                             and _dist((p.centroid[0], p.centroid[2]), (o.centroid[0], o.centroid[2])) < 2.0})
            desc = (f"a {o.label} (detector score {o.score:.2f}, seen in {o.n_views} views) {d:.1f} m away"
                    + (f"; near it: {', '.join(others)}" if others else ""))
            self._ask(requests, "verify", [desc], [o.goal], view.now_s + self.cfg.verify_deadline_s,
                      object_id=o.id, distance_m=d)
            asked.add(o.id)
            self._record(records, view, "verify", "recheck within 3 m" if recheck else "candidate confirmed",
                         object=o.id, label=o.label, distance_m=round(d, 2))

    def _verdict(self, oid: int) -> dict[str, Any]:
        return self.verdicts.setdefault(oid, {"rejections": 0, "accepted_at_m": None, "asked_views": 0,
                                              "asked_m": math.inf, "retry_at": -math.inf})

    def _fold_answers(self, view: View, requests: list[Request], records: list[dict[str, Any]]) -> None:
        for a in view.answers:
            req = self.pending.pop(a.id, None)
            if req is None or a.index != view.index:
                continue
            if req.kind == "synonyms":
                self._fold_synonyms(view, req, a, requests, records)
            elif req.kind == "choose":
                self.choose_pending = False
                self._fold_choice(view, req, a, records)
            elif req.kind == "verify":
                self._fold_verdict(view, req, a, records)

    def _fold_synonyms(self, view: View, req: Request, a: m.VlmAnswerMeta, requests: list[Request],
                       records: list[dict[str, Any]]) -> None:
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

    def _fold_choice(self, view: View, req: Request, a: m.VlmAnswerMeta, records: list[dict[str, Any]]) -> None:
        if a.error is not None or a.choice is None or not 0 <= a.choice < len(req.points):
            self._record(records, view, "choice_ignored", a.error or "no choice", request=a.id)
            return
        chosen = req.points[a.choice]
        usable = self._usable(view.frontiers)
        if self.phase != "explore" or not any(_dist(chosen, f) <= self.cfg.keep_frontier_m for f in usable):
            self._record(records, view, "choice_stale", "the chosen frontier is gone", request=a.id)
            return
        if self.frontier is None or _dist(chosen, self.frontier) > self.cfg.keep_frontier_m:
            self.frontier = chosen
            self._set_goal(view, "point", "VLM choice", chosen, self.cfg.reached_m / 2)
        self._record(records, view, "frontier", "VLM choice", frontier=list(chosen), probs=a.probs,
                     latency_ms=a.latency_ms)

    def _fold_verdict(self, view: View, req: Request, a: m.VlmAnswerMeta, records: list[dict[str, Any]]) -> None:
        oid = req.object_id
        assert oid is not None
        v = self._verdict(oid)
        if a.error is not None or a.p_yes is None:  # never read as yes: asked again a little later
            v["asked_views"], v["retry_at"] = 0, view.now_s + 2.0
            self._record(records, view, "verdict_ignored", a.error or "no p_yes", object=oid)
            return
        obj = next((o for o in view.objects if o.id == oid), None)
        if a.p_yes >= self.cfg.accept_p_yes and obj is not None:
            v["accepted_at_m"] = req.distance_m
            provisional = req.distance_m >= self.cfg.provisional_m
            if self.target is None or self.target.id == oid:
                self.target, self.target_provisional = obj, provisional
            self._record(records, view, "accept", f"p_yes {a.p_yes:.2f}", object=oid, provisional=provisional,
                         distance_m=round(req.distance_m, 2), p_yes=a.p_yes, point=list(req.points[0]))
            return
        if a.p_yes <= self.cfg.reject_p_yes:
            v["rejections"] += 1
        if self.target is not None and self.target.id == oid:
            self.target = None  # a provisional target not confirmed up close: back to exploring
            self.phase = "explore"
            self.frontier = None
        self._record(records, view, "reject", f"p_yes {a.p_yes:.2f}", object=oid, rejections=v["rejections"],
                     p_yes=a.p_yes, point=list(req.points[0]))

    def _approach(self, view: View, requests: list[Request], records: list[dict[str, Any]]) -> None:
        assert self.target is not None
        cur = next((o for o in view.objects if o.id == self.target.id), None)
        if cur is None or cur.blacklisted or cur.goal is None:
            self._record(records, view, "target_lost", "the target left the object graph", object=self.target.id)
            self.target, self.phase, self.frontier = None, "explore", None
            return
        self.target = cur
        goal = cur.goal
        d = _dist(view.pose[:2], goal)
        if self.goal.kind != "point" or _dist((self.goal.x, self.goal.z), goal) > 0.2:
            self._set_goal(view, "point", f"approach {cur.label}", goal, self.cfg.stop_radius_m / 2)
        if view.nav is not None and view.nav.goal_id == self.goal.id and view.nav.state == "unreachable":
            self._give_up_target(view, records, cur, "target_unreachable", "no path to the target")
            return
        t0, p0 = self.progress_anchor
        if _dist(view.pose[:2], p0) >= self.cfg.progress_m:
            self.progress_anchor = (view.now_s, view.pose[:2])
        elif view.now_s - t0 >= self.cfg.progress_s and d > self.cfg.stall_radius_m:
            self._give_up_target(view, records, cur, "target_stuck",
                                 f"no progress towards it in {self.cfg.progress_s:.0f} s, {d:.1f} m away")
            return
        if self.target_provisional:
            return  # the re-verification within 3 m decides
        if d <= self.cfg.stop_radius_m:
            self._stop(view, records, "found", f"within {d:.2f} m of the {cur.label}")
            return
        if d <= self.cfg.stall_radius_m:
            self.near_since = self.near_since if self.near_since is not None else view.now_s
            if view.now_s - self.near_since >= self.cfg.stall_s:
                self._stop(view, records, "found", f"stalled {d:.2f} m from the {cur.label}")
        else:
            self.near_since = None

    def _give_up_target(self, view: View, records: list[dict[str, Any]], obj: m.MapObject, kind: str,
                        why: str) -> None:
        """No way to the target (nav says so, or the robot got nowhere for a while): back to exploring,
        the object counted out as if rejected three times."""
        v = self._verdict(obj.id)
        v["rejections_before_give_up"], v["was_provisional"] = v["rejections"], self.target_provisional
        v["rejections"] = self.cfg.blacklist_after
        self._record(records, view, kind, why, object=obj.id)
        self.target, self.phase, self.frontier = None, "explore", None
        self.progress_anchor = (view.now_s, view.pose[:2])

    def _retry_target(self, view: View, records: list[dict[str, Any]]) -> bool:
        """Nothing left to explore: the nearest accepted target that was given up (no path then, or
        no progress) gets one more approach, on the map as it is now, before the episode ends."""
        pos = view.pose[:2]
        given_up = [o for o in self._candidates(view) if "rejections_before_give_up" in self._verdict(o.id)
                    and not self._verdict(o.id).get("retried")]
        if not given_up:
            return False
        obj = min(given_up, key=lambda o: _dist(pos, o.goal))
        v = self._verdict(obj.id)
        v["retried"], v["rejections"] = True, v["rejections_before_give_up"]
        self.target, self.target_provisional = obj, v["was_provisional"]
        self.phase, self.frontier, self.no_frontier_since = "approach", None, None
        self.progress_anchor, self.near_since = (view.now_s, pos), None
        self._record(records, view, "retry_target", "explored: one more approach to a target given up",
                     object=obj.id, label=obj.label)
        return True

    def _stop(self, view: View, records: list[dict[str, Any]], reason: str, why: str) -> None:
        self._set_goal(view, "stop", reason)
        self.stopped = True
        self._record(records, view, "stop", why, end_reason=reason)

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
            if now_s > req.deadline_s + 2.0:
                del self.pending[rid]
                if req.kind == "choose":
                    self.choose_pending = False
