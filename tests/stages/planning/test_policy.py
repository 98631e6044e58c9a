"""RTNav's decision rules, each on hand-made states."""

from __future__ import annotations

import math

import pytest

from stages.common import messages as m
from stages.planning.policy import PolicyConfig, RtnavPolicy, View


def obj(oid: int, label: str, x: float, z: float, confirmed: bool = True, **kw) -> m.MapObject:
    fields = dict(id=oid, label=label, score=0.7, centroid=(x, 0.5, z), n_views=3, confirmed=confirmed,
                  blacklisted=False, provisional=False, goal=(x, z))
    fields.update(kw)
    return m.MapObject(**fields)


def view(t: float, pose=(0.0, 0.0, 0.0), frontiers=(), objects=(), labels=("couch",), nav=None, answers=()) -> View:
    return View(t, 0, "couch", pose, list(frontiers), list(objects), list(labels), nav, list(answers))


def spun(policy: RtnavPolicy, t0: float = 0.0, pose=(0.0, 0.0)) -> float:
    """Turn the robot once around in 13 ticks of 30 deg; returns the time after."""
    t = t0
    for k in range(14):
        policy.tick(view(t, (pose[0], pose[1], math.radians(30) * k)))
        t += 1.0
    return t


def nav(goal_id: int, state: str) -> m.NavStatusMeta:
    return m.NavStatusMeta(index=0, goal_id=goal_id, state=state)


def answer(rid: int, kind: str, **kw) -> m.VlmAnswerMeta:
    return m.VlmAnswerMeta(id=rid, kind=kind, index=0, latency_ms=100.0, **kw)


def test_an_episode_starts_with_a_full_spin() -> None:
    p = RtnavPolicy()
    d = p.tick(view(0.0))
    assert d.goal.kind == "spin" and p.phase == "spin"
    t = spun(p)
    assert p.phase == "explore"
    d = p.tick(view(t, (0.0, 0.0, 0.0), frontiers=[(3.0, 0.0)]))
    assert d.goal.kind == "point" and (d.goal.x, d.goal.z) == (3.0, 0.0)


def test_fallback_prefers_near_frontiers_ahead() -> None:
    p = RtnavPolicy()
    t = spun(p)
    # facing -z: (0, -2) is ahead at 2 m; (2, 0) is to the side at 2 m; (0, 2.5) is behind
    d = p.tick(view(t, (0.0, 0.0, 0.0), frontiers=[(2.0, 0.0), (0.0, 2.5), (0.0, -2.0)]))
    assert (d.goal.x, d.goal.z) == (0.0, -2.0)
    assert [r.kind for r in d.requests] == ["choose"] and len(d.requests[0].candidates) == 3


def test_the_current_frontier_is_kept_until_reached_gone_or_unreachable() -> None:
    p = RtnavPolicy()
    t = spun(p)
    first = p.tick(view(t, frontiers=[(0.0, -2.0), (3.0, 0.0)])).goal
    # a new list with the frontier moved by 0.3 m (< 0.5): kept
    again = p.tick(view(t + 0.1, frontiers=[(0.0, -2.3), (3.0, 0.0)])).goal
    assert again.id == first.id
    # gone from the list: a new one
    gone = p.tick(view(t + 0.2, frontiers=[(3.0, 0.0)])).goal
    assert gone.id != first.id and (gone.x, gone.z) == (3.0, 0.0)
    # navigation says it is unreachable: dropped; twice within 1 m: banned
    nxt = p.tick(view(t + 0.3, frontiers=[(3.0, 0.0), (0.0, 4.0)], nav=nav(gone.id, "unreachable"))).goal
    assert (nxt.x, nxt.z) == (3.0, 0.0)  # failed once: still usable
    last = p.tick(view(t + 0.4, frontiers=[(3.0, 0.0), (0.0, 4.0)], nav=nav(nxt.id, "unreachable"))).goal
    assert (last.x, last.z) == (0.0, 4.0) and any(math.dist(b, (3.0, 0.0)) < 0.1 for b in p.banned)


def test_a_vlm_choice_switches_frontier_and_a_late_or_failed_one_does_not() -> None:
    p = RtnavPolicy()
    t = spun(p)
    d = p.tick(view(t, frontiers=[(0.0, -2.0), (4.0, 0.0)]))
    req = d.requests[0]
    chosen = req.points.index((4.0, 0.0))
    d = p.tick(view(t + 0.5, frontiers=[(0.0, -2.0), (4.0, 0.0)], answers=[answer(req.id, "choose", choice=chosen,
                                                                                   probs=[0.2, 0.8])]))
    assert (d.goal.x, d.goal.z) == (4.0, 0.0)
    p2 = RtnavPolicy()
    t = spun(p2)
    d = p2.tick(view(t, frontiers=[(0.0, -2.0), (4.0, 0.0)]))
    req = d.requests[0]
    d = p2.tick(view(t + 0.5, frontiers=[(0.0, -2.0), (4.0, 0.0)], answers=[answer(req.id, "choose", error="expired")]))
    assert (d.goal.x, d.goal.z) == (0.0, -2.0)  # the fallback stands


def test_verification_accepts_above_the_threshold_and_approach_stops_near() -> None:
    p = RtnavPolicy(PolicyConfig(accept_p_yes=0.9))
    t = spun(p)
    couch = obj(7, "couch", 0.0, -2.0)
    d = p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[couch, obj(8, "chair", 1.0, 1.0)]))
    (verify,) = [r for r in d.requests if r.kind == "verify"]
    assert verify.object_id == 7 and "couch" in verify.candidates[0]
    d = p.tick(view(t + 0.1, frontiers=[(5.0, 0.0)], objects=[couch], answers=[answer(verify.id, "verify", p_yes=0.8)]))
    assert p.target is None  # 0.8 < 0.9: not accepted, not a confident rejection
    assert p.verdicts[7].rejections == 0
    d = p.tick(view(t + 0.2, frontiers=[(5.0, 0.0)], objects=[couch]))
    assert not [r for r in d.requests if r.kind == "verify"]  # the same evidence: not asked again
    couch = obj(7, "couch", 0.0, -2.0, n_views=4)
    d = p.tick(view(t + 0.25, frontiers=[(5.0, 0.0)], objects=[couch]))  # a new view: asked again
    (verify,) = [r for r in d.requests if r.kind == "verify"]
    d = p.tick(view(t + 0.3, frontiers=[(5.0, 0.0)], objects=[couch],
                    answers=[answer(verify.id, "verify", p_yes=0.95)]))
    assert p.phase == "approach" and d.goal.kind == "point" and (d.goal.x, d.goal.z) == (0.0, -2.0)
    d = p.tick(view(t + 5, pose=(0.0, -1.5, 0.0), frontiers=[(5.0, 0.0)], objects=[couch]))
    assert d.goal.kind == "stop" and d.goal.reason == "found"


def test_a_verification_names_the_object_by_its_core_not_its_goal() -> None:
    """The goal is the object's edge nearest the robot (a TV's cabinet front, 0.7 m from the TV's
    centre); the oracle stand-in judges the request's point, so it must be the object itself."""
    p = RtnavPolicy(PolicyConfig())
    t = spun(p)
    tv = obj(7, "tv", 0.0, -3.0, goal=(0.0, -2.3), core=(0.0, -3.0))
    d = p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[tv], labels=("tv",)))
    (verify,) = [r for r in d.requests if r.kind == "verify"]
    assert verify.points == [(0.0, -3.0)]


def test_three_confident_rejections_blacklist_and_errors_never_count_as_yes() -> None:
    p = RtnavPolicy()
    t = spun(p)
    for k, a in enumerate([dict(p_yes=0.1), dict(error="malformed"), dict(p_yes=0.3), dict(p_yes=0.2)]):
        couch = obj(7, "couch", 0.0, -2.0, n_views=3 + k)  # more evidence each time
        d = p.tick(view(t + 3 * k, frontiers=[(5.0, 0.0)], objects=[couch]))
        (verify,) = [r for r in d.requests if r.kind == "verify"]
        p.tick(view(t + 3 * k + 0.5, frontiers=[(5.0, 0.0)], objects=[couch],
                    answers=[answer(verify.id, "verify", **a)]))
        assert p.target is None
    assert p.verdicts[7].rejections == 3
    couch = obj(7, "couch", 0.0, -2.0, n_views=9)
    d = p.tick(view(t + 20, frontiers=[(5.0, 0.0)], objects=[couch]))
    assert not [r for r in d.requests if r.kind == "verify"]  # blacklisted: never asked again


def test_a_target_accepted_from_afar_is_verified_again_up_close() -> None:
    p = RtnavPolicy()
    t = spun(p)
    couch = obj(7, "couch", 0.0, -5.0)
    d = p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[couch]))
    (verify,) = d.requests[-1:]
    p.tick(view(t + 0.1, frontiers=[(5.0, 0.0)], objects=[couch], answers=[answer(verify.id, "verify", p_yes=0.97)]))
    assert p.target_provisional  # seen from 5 m
    d = p.tick(view(t + 5, pose=(0.0, -4.5, 0.0), frontiers=[(5.0, 0.0)], objects=[couch]))
    assert d.goal.kind == "point"  # no stop while provisional, however close
    (recheck,) = [r for r in d.requests if r.kind == "verify"]
    d = p.tick(view(t + 6, pose=(0.0, -4.5, 0.0), frontiers=[(5.0, 0.0)], objects=[couch],
                    answers=[answer(recheck.id, "verify", p_yes=0.2)]))
    assert p.target is None and p.phase == "explore"  # rejected up close: back to exploring


def test_a_target_rejected_up_close_after_an_acceptance_from_afar_is_asked_again_with_new_views() -> None:
    """val 0-0 at 3945194: a true TV accepted at p_yes 0.97 from 4.4 m, then 0.03 at the check within
    3 m (the oracle's 5% wrong answer), was never asked again (its acceptance from afar stood, and an
    accepted object is not asked), and the episode ended explored, one rejection of three used."""
    p = RtnavPolicy()
    t = spun(p)
    target = obj(7, "couch", 0.0, -5.0)  # the TV, as the couch these helpers ask for
    (verify,) = p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[target])).requests[-1:]
    p.tick(view(t + 0.1, frontiers=[(5.0, 0.0)], objects=[target], answers=[answer(verify.id, "verify", p_yes=0.97)]))
    near = (0.0, -2.5, 0.0)
    (recheck,) = verify_requests(p.tick(view(t + 5, pose=near, frontiers=[(5.0, 0.0)], objects=[target])))
    p.tick(view(t + 5.1, pose=near, frontiers=[(5.0, 0.0)], objects=[target],
                answers=[answer(recheck.id, "verify", p_yes=0.03)]))
    assert p.target is None
    # no new evidence, no question
    assert not verify_requests(p.tick(view(t + 6, pose=near, frontiers=[(5.0, 0.0)], objects=[target])))
    seen_more = obj(7, "couch", 0.0, -5.0, n_views=5)
    (again,) = verify_requests(p.tick(view(t + 7, pose=near, frontiers=[(5.0, 0.0)], objects=[seen_more])))
    d = p.tick(view(t + 7.1, pose=near, frontiers=[(5.0, 0.0)], objects=[seen_more],
                    answers=[answer(again.id, "verify", p_yes=0.97)]))
    assert p.target.id == 7 and not p.target_provisional and p.phase == "approach"
    assert [r["kind"] for r in d.records][:2] == ["accept", "approach"]


def verify_requests(d) -> list:
    return [r for r in d.requests if r.kind == "verify"]


def test_failed_verifications_are_retried_a_bounded_number_of_times_then_left_undecided() -> None:
    p = RtnavPolicy()  # the shipped verify_retry_s 2 and verify_failures_max 3
    t = spun(p)
    couch = obj(7, "couch", 0.0, -2.0)
    records: list[dict] = []
    for k, error in enumerate(["timeout", "unavailable", "malformed"]):
        (verify,) = verify_requests(p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[couch])))
        d = p.tick(view(t + 0.5, frontiers=[(5.0, 0.0)], objects=[couch],
                        answers=[answer(verify.id, "verify", error=error)]))
        records += d.records
        assert p.target is None and p.verdicts[7].failures == k + 1
        if k < 2:  # asked again, the same evidence and all, but not before verify_retry_s
            assert not verify_requests(p.tick(view(t + 1.5, frontiers=[(5.0, 0.0)], objects=[couch])))
        t += 3.0
    assert [r["reason"] for r in records if r["kind"] == "verdict_ignored"] == ["timeout", "unavailable", "malformed"]
    (given_up,) = [r for r in records if r["kind"] == "verify_given_up"]
    assert (given_up["object"], given_up["failures"], given_up["reason"]) == (7, 3, "malformed")
    # undecided: neither accepted nor blacklisted, and never asked again in the episode, whatever new evidence
    v = p.verdicts[7]
    assert v.rejections == 0 and v.accepted_at_m is None and p.target is None
    for k in range(5):
        closer = obj(7, "couch", 0.0, -2.0, n_views=10 + k)
        d = p.tick(view(t + 10 * k, pose=(0.0, -1.0, 0.0), frontiers=[(5.0, 0.0)], objects=[closer]))
        assert not verify_requests(d) and not [r for r in d.records if r["kind"] == "verify_given_up"]
    # another couch is asked about as usual
    d = p.tick(view(t + 60, frontiers=[(5.0, 0.0)], objects=[couch, obj(8, "couch", 3.0, -2.0)]))
    assert [r.object_id for r in verify_requests(d)] == [8]


def test_the_bound_is_a_policy_field_and_rejections_still_blacklist() -> None:
    p = RtnavPolicy(PolicyConfig(verify_failures_max=1))
    t = spun(p)
    couch, other = obj(7, "couch", 0.0, -2.0), obj(8, "couch", 3.0, -2.0)
    reqs = {r.object_id: r for r in verify_requests(p.tick(view(t, frontiers=[(5.0, 0.0)],
                                                                      objects=[couch, other])))}
    d = p.tick(view(t + 0.5, frontiers=[(5.0, 0.0)], objects=[couch, other],
                    answers=[answer(reqs[7].id, "verify", error="refused"),
                             answer(reqs[8].id, "verify", p_yes=0.1)]))
    assert [r["kind"] for r in d.records if r["kind"] in ("verify_given_up", "reject")] == ["verify_given_up",
                                                                                            "reject"]
    assert p.verdicts[7].rejections == 0 and p.verdicts[8].rejections == 1


def test_a_provisional_target_whose_recheck_keeps_failing_is_dropped_undecided() -> None:
    p = RtnavPolicy()
    t = spun(p)
    couch = obj(7, "couch", 0.0, -5.0)
    (verify,) = verify_requests(p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[couch])))
    p.tick(view(t + 0.1, frontiers=[(5.0, 0.0)], objects=[couch], answers=[answer(verify.id, "verify", p_yes=0.97)]))
    assert p.target_provisional  # seen from 5 m
    near = (0.0, -4.5, 0.0)
    t += 5
    records: list[dict] = []
    for _ in range(3):  # the recheck up close is asked again after each error, at most 3 times
        (recheck,) = verify_requests(p.tick(view(t, pose=near, frontiers=[(5.0, 0.0)], objects=[couch])))
        d = p.tick(view(t + 0.5, pose=near, frontiers=[(5.0, 0.0)], objects=[couch],
                        answers=[answer(recheck.id, "verify", error="timeout")]))
        records += d.records
        t += 3.0
    assert [r["kind"] for r in records].count("verify_given_up") == 1
    assert p.target is None and p.phase == "explore" and p.verdicts[7].rejections == 0  # not blacklisted
    d = p.tick(view(t, pose=near, frontiers=[(5.0, 0.0)], objects=[couch]))
    assert not verify_requests(d) and p.target is None and d.goal.kind != "stop"


def test_a_new_episode_asks_again_about_an_object_given_up() -> None:
    p = RtnavPolicy(PolicyConfig(verify_failures_max=1))
    t = spun(p)
    couch = obj(7, "couch", 0.0, -2.0)
    (verify,) = verify_requests(p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[couch])))
    p.tick(view(t + 0.5, frontiers=[(5.0, 0.0)], objects=[couch],
                answers=[answer(verify.id, "verify", error="timeout")]))
    assert not verify_requests(p.tick(view(t + 5, frontiers=[(5.0, 0.0)], objects=[couch])))
    nxt = View(t + 6, 1, "couch", (0.0, 0.0, 0.0), [(5.0, 0.0)], [couch], ["couch"], None)
    assert verify_requests(p.tick(nxt))  # the verdicts are the episode's


def test_no_progress_bans_the_frontier_and_no_frontier_ends_explored() -> None:
    p = RtnavPolicy()
    t = spun(p)
    d = p.tick(view(t, frontiers=[(0.0, -3.0), (4.0, 0.0)]))
    first = (d.goal.x, d.goal.z)
    d = p.tick(view(t + 21, frontiers=[(0.0, -3.0), (4.0, 0.0)]))  # 21 s without moving
    assert (d.goal.x, d.goal.z) != first and any(math.dist(b, first) < 0.1 for b in p.banned)
    t += 22
    for k in range(60):  # no frontier at all: spin again after 5 s, then stop as explored
        d = p.tick(view(t + k * 0.5, pose=(4.0, 0.0, math.radians(30) * k)))
    assert d.goal.kind == "stop" and d.goal.reason == "explored"
    assert p.spins == 2


def test_turning_left_and_right_on_the_spot_bans_the_frontier() -> None:
    p = RtnavPolicy()
    t = spun(p)
    d = p.tick(view(t, frontiers=[(0.0, -3.0), (4.0, 0.0)]))
    first = (d.goal.x, d.goal.z)
    for k in range(1, 80):  # 0.1 s ticks, yaw swinging 10 deg left and right every 0.5 s, in place
        yaw = math.radians(10) * (1 if (k // 5) % 2 else -1) * ((k % 5) / 5)
        d = p.tick(view(t + 0.1 * k, (0.0, 0.0, yaw), frontiers=[(0.0, -3.0), (4.0, 0.0)]))
        if p.banned:
            break
    assert any(math.dist(b, first) < 0.1 for b in p.banned) and (d.goal.x, d.goal.z) != first
    assert 5.0 <= 0.1 * k <= 8.0  # after the 5 s hold, not at the first flips


def test_synonyms_proposed_ranked_and_confirmed_at_the_episode_start() -> None:
    asked: list[list[str]] = []

    def ranker(aliases: list[str]) -> list[str]:
        asked.append(aliases)
        return ["couch", "bench", "chair"]

    p = RtnavPolicy(ranker=ranker)
    d = p.tick(view(0.0))
    (req,) = [r for r in d.requests if r.kind == "synonyms"]
    assert req.candidates == [] and d.queries is None  # first the proposal
    d = p.tick(view(0.5, answers=[answer(req.id, "synonyms", synonyms=["sofa", "settee"])]))
    (conf,) = [r for r in d.requests if r.kind == "synonyms"]
    assert asked == [["sofa", "settee"]] and conf.candidates == ["bench", "chair"]  # couch is a target label already
    d = p.tick(view(1.0, answers=[answer(conf.id, "synonyms", synonyms=["bench"], probs=[0.8, 0.2])]))
    assert d.queries == ["bench"]
    assert p.tick(view(1.5)).queries is None  # said once


def test_failed_synonyms_leave_the_detector_to_its_own_match() -> None:
    p = RtnavPolicy(ranker=lambda aliases: ["bench"])
    (req,) = [r for r in p.tick(view(0.0)).requests if r.kind == "synonyms"]
    d = p.tick(view(0.5, answers=[answer(req.id, "synonyms", error="malformed")]))
    assert not [r for r in d.requests if r.kind == "synonyms"] and d.queries is None
    assert not [r for r in RtnavPolicy().tick(view(0.0)).requests if r.kind == "synonyms"]  # no ranker: not asked


def test_an_approach_that_gets_nowhere_gives_the_target_up() -> None:
    p = RtnavPolicy()
    t = spun(p)
    couch = obj(7, "couch", 0.0, -5.0)  # accepted from 5 m: provisional, yet the watchdog holds
    (verify,) = p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[couch])).requests[-1:]
    p.tick(view(t + 0.1, frontiers=[(5.0, 0.0)], objects=[couch], answers=[answer(verify.id, "verify", p_yes=0.97)]))
    assert p.phase == "approach"
    d = p.tick(view(t + 10, pose=(0.0, -0.1, 0.0), frontiers=[(5.0, 0.0)], objects=[couch]))
    assert p.phase == "approach"  # 10 s: not yet
    d = p.tick(view(t + 21, pose=(0.0, -0.1, 0.0), frontiers=[(5.0, 0.0)], objects=[couch]))
    assert p.target is None and p.phase == "explore" and p.verdicts[7].rejections == 3
    assert any(r["kind"] == "target_stuck" for r in d.records)
    # moving towards it keeps the approach going
    p = RtnavPolicy()
    t = spun(p)
    (verify,) = p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[couch])).requests[-1:]
    p.tick(view(t + 0.1, frontiers=[(5.0, 0.0)], objects=[couch], answers=[answer(verify.id, "verify", p_yes=0.97)]))
    for k in range(1, 5):
        p.tick(view(t + 10 * k, pose=(0.0, -0.5 * k, 0.0), frontiers=[(5.0, 0.0)], objects=[couch]))
    assert p.phase == "approach" and p.target is not None


def test_a_target_given_up_gets_one_more_approach_before_the_episode_ends_explored() -> None:
    p = RtnavPolicy()
    t = spun(p)
    couch = obj(7, "couch", 0.0, -2.0)
    (verify,) = p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[couch])).requests[-1:]
    p.tick(view(t + 0.1, frontiers=[(5.0, 0.0)], objects=[couch], answers=[answer(verify.id, "verify", p_yes=0.97)]))
    p.tick(view(t + 21, frontiers=[(5.0, 0.0)], objects=[couch]))  # no progress: given up
    assert p.target is None and p.phase == "explore"

    def run_out(t0: float) -> list[dict]:
        """No frontier left: spin, then the end of exploring; the records on the way."""
        out = []
        for k in range(80):
            d = p.tick(view(t0 + k * 0.5, pose=(0.0, 0.0, math.radians(30) * k), objects=[couch]))
            out += d.records
            if p.phase == "approach" or p.stopped:
                break
        return out

    records = run_out(t + 22)
    assert [r["kind"] for r in records if r["kind"] in ("retry_target", "stop")] == ["retry_target"]
    assert p.phase == "approach" and p.target.id == 7 and not p.stopped
    t = records[-1]["t"]
    d = p.tick(view(t + 0.1, objects=[couch]))
    assert d.goal.kind == "point" and (d.goal.x, d.goal.z) == (0.0, -2.0)
    p.tick(view(t + 21, objects=[couch]))  # stuck again: given up for good
    assert p.target is None
    records = run_out(t + 22)
    assert p.stopped and p.goal.reason == "explored" and not any(r["kind"] == "retry_target" for r in records)


def test_an_object_accepted_during_another_approach_is_the_target_once_that_one_is_given_up() -> None:
    """val 2-0 at 0f6efcc: a true plant accepted at p_yes 0.97 while the robot was stuck on another was
    never approached (once accepted, an object is not asked again), and the episode ended explored."""
    p = RtnavPolicy()
    t = spun(p)
    first, second, third = obj(7, "couch", 0.0, -2.0), obj(8, "couch", 4.0, 0.0), obj(9, "couch", -6.0, 0.0)
    (verify,) = p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[first])).requests[-1:]
    p.tick(view(t + 0.1, frontiers=[(5.0, 0.0)], objects=[first], answers=[answer(verify.id, "verify", p_yes=0.97)]))
    assert p.target.id == 7
    both = [first, second, third]
    asked = [r for r in p.tick(view(t + 1, frontiers=[(5.0, 0.0)], objects=both)).requests if r.kind == "verify"]
    d = p.tick(view(t + 1.1, frontiers=[(5.0, 0.0)], objects=both,
                    answers=[answer(r.id, "verify", p_yes=0.97) for r in asked]))
    assert sorted(r["object"] for r in d.records if r["kind"] == "accept") == [8, 9] and p.target.id == 7
    d = p.tick(view(t + 21, frontiers=[(5.0, 0.0)], objects=both))  # no progress on 7: given up
    assert [r["kind"] for r in d.records] == ["target_stuck"] and p.target is None
    d = p.tick(view(t + 21.1, frontiers=[(5.0, 0.0)], objects=both))
    assert [r["kind"] for r in d.records] == ["accepted_earlier", "approach"]
    assert p.phase == "approach" and p.target.id == 8  # the nearer of the two waiting
    assert p.accepted.provisional  # accepted from 4 m: verified again within 3 m, as when it was accepted
    p.tick(view(t + 42, frontiers=[(5.0, 0.0)], objects=both))  # stuck on 8 too: 9 next, then none
    p.tick(view(t + 42.1, frontiers=[(5.0, 0.0)], objects=both))
    assert p.target.id == 9
    p.tick(view(t + 63, frontiers=[(5.0, 0.0)], objects=both))
    p.tick(view(t + 63.1, frontiers=[(5.0, 0.0)], objects=both))
    assert p.target is None and p.phase == "explore"


def test_a_second_approach_starts_with_a_fresh_stall_timer() -> None:
    p = RtnavPolicy()
    t = spun(p)
    first, second = obj(7, "couch", 0.0, -2.0), obj(8, "couch", 1.0, -1.5)
    (verify,) = [r for r in p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[first])).requests if r.kind == "verify"]
    p.tick(view(t + 0.1, frontiers=[(5.0, 0.0)], objects=[first], answers=[answer(verify.id, "verify", p_yes=0.95)]))
    near = (0.0, -1.0, 0.0)  # 1.0 m from the first's goal point: inside the stall radius, outside the stop radius
    assert p.tick(view(t + 1, near, frontiers=[(5.0, 0.0)], objects=[first])).goal.kind == "point"  # stalling since t+1
    p.tick(view(t + 2, near, frontiers=[(5.0, 0.0)], objects=[]))  # the first leaves the object graph
    assert p.phase == "explore" and p.target is None
    d = p.tick(view(t + 10, near, frontiers=[(5.0, 0.0)], objects=[second]))  # 1.1 m away: near as well
    (verify,) = [r for r in d.requests if r.kind == "verify"]
    d = p.tick(view(t + 10.1, near, frontiers=[(5.0, 0.0)], objects=[second],
                    answers=[answer(verify.id, "verify", p_yes=0.95)]))
    assert p.phase == "approach" and d.goal.kind == "point"  # not stopped on the first approach's timer
    assert p.tick(view(t + 14, near, objects=[second])).goal.kind == "point"
    d = p.tick(view(t + 15.2, near, objects=[second]))  # its own 5 s near it
    assert d.goal.kind == "stop" and d.goal.reason == "found" and "stalled" in d.records[-1]["reason"]


def approaching(target: m.MapObject) -> tuple[RtnavPolicy, float]:
    """A policy approaching `target` (accepted from 2 m, not provisional); returns it and the time."""
    p = RtnavPolicy()
    t = spun(p)
    (verify,) = [r for r in p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[target])).requests if r.kind == "verify"]
    p.tick(view(t + 0.1, frontiers=[(5.0, 0.0)], objects=[target], answers=[answer(verify.id, "verify", p_yes=0.95)]))
    assert p.phase == "approach"
    return p, t + 0.2


def test_getting_nearer_inside_the_stall_radius_is_no_stall() -> None:
    """Round a corner near the goal (0-8 at da87e61 stopped 0.97 m from a TV it was still driving
    towards): the stall stop waits for 5 s with no 0.1 m of progress, not 5 s near the goal."""
    p, t = approaching(obj(7, "couch", 0.0, -2.0))
    for k, d_m in enumerate((1.15, 1.0, 0.85, 0.7, 0.55)):  # 0.15 m nearer each second, 4 s near it
        d = p.tick(view(t + k, (0.0, d_m - 2.0, 0.0), objects=[obj(7, "couch", 0.0, -2.0)]))
        assert d.goal.kind == "point", d.records
    d = p.tick(view(t + 8.9, (0.0, -1.45, 0.0), objects=[obj(7, "couch", 0.0, -2.0)]))
    assert d.goal.kind == "point"  # near it for 8.9 s, but no nearer for 4.9 s
    d = p.tick(view(t + 9.1, (0.0, -1.47, 0.0), objects=[obj(7, "couch", 0.0, -2.0)]))
    assert d.goal.kind == "stop" and d.records[-1]["reason"] == "stalled 0.53 m from the couch"


def test_a_shortening_path_or_a_moved_goal_point_is_no_stall() -> None:
    p, t = approaching(obj(7, "couch", 0.0, -2.0))
    goal = p.tick(view(t, (0.0, -1.0, 0.0), objects=[obj(7, "couch", 0.0, -2.0)])).goal
    # 1.0 m away the whole time, round a corner: the path left shrinks by 0.15 m a second
    for k in range(8):
        status = m.NavStatusMeta(index=0, goal_id=goal.id, state="following", remaining_m=2.5 - 0.15 * k)
        d = p.tick(view(t + 1 + k, (0.0, -1.0, 0.0), objects=[obj(7, "couch", 0.0, -2.0)], nav=status))
        assert d.goal.kind == "point", d.records
    # the goal point moves 0.3 m (a new goal): its 5 s start afresh, though no nearer than before
    d = p.tick(view(t + 8.5, (0.0, -1.0, 0.0), objects=[obj(7, "couch", 0.3, -2.0)]))
    assert d.goal.kind == "point" and d.goal.id != goal.id
    assert p.tick(view(t + 13.4, (0.0, -1.0, 0.0), objects=[obj(7, "couch", 0.3, -2.0)])).goal.kind == "point"
    d = p.tick(view(t + 13.6, (0.0, -1.0, 0.0), objects=[obj(7, "couch", 0.3, -2.0)]))
    assert d.goal.kind == "stop" and d.records[-1]["reason"] == "stalled 1.04 m from the couch"


def test_a_target_the_graph_merges_into_another_object_of_its_labels_goes_on_as_that_object() -> None:
    """Before: the target's id gone from the graph was `target_lost` (back to exploring), and the
    object it merged into, a candidate never confirmed or asked, started from nothing."""
    p, t = approaching(obj(9, "couch", 0.0, -2.0))
    keeper = obj(4, "couch", 0.2, -2.1, n_views=1, confirmed=False, merged_ids=[9])  # the lower id survives
    d = p.tick(view(t, (0.0, -1.0, 0.0), objects=[keeper]))
    assert p.phase == "approach" and p.target.id == 4 and not p.target_provisional
    (rec,) = [r for r in d.records if r["kind"] == "target_merged"]
    assert (rec["object"], rec["merged"]) == (4, 9) and not [r for r in d.records if r["kind"] == "target_lost"]
    assert p.verdicts[4].accepted_at_m == p.verdicts[9].accepted_at_m
    assert (d.goal.kind, d.goal.x, d.goal.z) == ("point", 0.2, -2.1)
    d = p.tick(view(t + 1, (0.0, -1.7, 0.0), objects=[keeper]))
    assert d.goal.kind == "stop" and d.goal.reason == "found"


@pytest.mark.parametrize("keeper, why", [
    (obj(4, "table", 0.2, -2.1, merged_ids=[9]), "merged into an object of another label"),
    (obj(4, "couch", 0.2, -2.1, merged_ids=[3]), "merged into none"),
])
def test_a_target_gone_from_the_graph_is_lost_unless_an_object_of_its_labels_took_it(keeper, why) -> None:
    p, t = approaching(obj(9, "couch", 0.0, -2.0))
    d = p.tick(view(t, (0.0, -1.0, 0.0), frontiers=[(5.0, 0.0)], objects=[keeper]))
    assert p.target is None and p.phase == "explore", why
    assert [r["kind"] for r in d.records if r["kind"].startswith("target_")] == ["target_lost"]


def test_an_answer_about_an_object_merged_away_since_is_about_the_object_it_became() -> None:
    p = RtnavPolicy()
    t = spun(p)
    couch = obj(9, "couch", 0.0, -2.0)
    (verify,) = verify_requests(p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[couch])))
    keeper = obj(4, "couch", 0.1, -2.0, merged_ids=[9])
    p.tick(view(t + 0.1, frontiers=[(5.0, 0.0)], objects=[keeper], answers=[answer(verify.id, "verify", p_yes=0.97)]))
    assert p.target is not None and p.target.id == 4 and p.phase == "approach"


def test_a_provisional_target_relabelled_by_the_graph_is_dropped_and_verified_afresh_if_it_turns_back() -> None:
    p = RtnavPolicy()
    t = spun(p)
    couch = obj(7, "couch", 0.0, -5.0)
    (verify,) = verify_requests(p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[couch])))
    p.tick(view(t + 0.1, frontiers=[(5.0, 0.0)], objects=[couch], answers=[answer(verify.id, "verify", p_yes=0.97)]))
    assert p.target_provisional and p.phase == "approach"  # accepted from 5 m: checked again within 3 m
    table = obj(7, "table", 0.0, -5.0)  # the same object, its votes now say table
    d = p.tick(view(t + 1, pose=(0.0, -1.0, 0.0), frontiers=[(5.0, 0.0)], objects=[table]))
    (rec,) = [r for r in d.records if r["kind"] == "target_relabelled"]
    assert (rec["label"], rec["accepted_label"]) == ("table", "couch") and p.target is None and p.phase == "explore"
    assert p.verdicts[7].rejections == 0 and p.verdicts[7].accepted_at_m is None  # neither rejected nor accepted
    d = p.tick(view(t + 2, pose=(0.0, -2.5, 0.0), frontiers=[(5.0, 0.0)], objects=[couch]))
    assert [r.object_id for r in verify_requests(d)] == [7]  # a couch again: asked afresh


def test_a_stop_records_the_label_it_was_accepted_as_and_the_label_it_stops_at() -> None:
    p = RtnavPolicy()
    t = spun(p)
    couch = obj(7, "couch", 0.0, -2.0)
    (verify,) = verify_requests(p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[couch])))
    p.tick(view(t + 0.1, frontiers=[(5.0, 0.0)], objects=[couch], answers=[answer(verify.id, "verify", p_yes=0.97)]))
    assert not p.target_provisional
    d = p.tick(view(t + 1, pose=(0.0, -1.8, 0.0), frontiers=[(5.0, 0.0)], objects=[obj(7, "bed", 0.0, -2.0)]))
    (stop,) = [r for r in d.records if r["kind"] == "stop"]
    assert (stop["label"], stop["accepted_label"], stop["end_reason"]) == ("bed", "couch", "found")


def test_the_detector_verifier_drops_a_relabelled_provisional_target_and_accepts_it_again_as_the_target() -> None:
    from stages.planning.policy import DetectorVerifier

    p = RtnavPolicy(PolicyConfig(verifier=DetectorVerifier(min_score=0.5)))
    t = spun(p)
    couch = obj(7, "couch", 0.0, -5.0)
    d = p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[couch]))
    assert [r["kind"] for r in d.records].count("accept") == 1 and p.target_provisional
    d = p.tick(view(t + 1, pose=(0.0, -1.0, 0.0), frontiers=[(5.0, 0.0)], objects=[obj(7, "table", 0.0, -5.0)]))
    assert "target_relabelled" in [r["kind"] for r in d.records] and p.target is None
    d = p.tick(view(t + 2, pose=(0.0, -2.5, 0.0), frontiers=[(5.0, 0.0)], objects=[couch]))
    assert [r["kind"] for r in d.records].count("accept") == 1 and p.target is not None  # within 3 m now
    assert not p.target_provisional


def test_the_detector_verifier_takes_the_target_categorys_own_threshold_where_it_has_one() -> None:
    from pydantic import ValidationError

    from stages.planning.policy import DetectorVerifier

    for by_category, accepted in (({}, True), ({"couch": 0.6}, False), ({"tv": 0.6}, True)):
        p = RtnavPolicy(PolicyConfig(verifier=DetectorVerifier(min_score=0.4, by_category=by_category)))
        t = spun(p)
        d = p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[obj(7, "couch", 0.0, -2.0, score=0.5)]))
        assert ([r["kind"] for r in d.records].count("accept") == 1) is accepted, by_category
    with pytest.raises(ValidationError, match="by_category: unknown categories sofa"):
        DetectorVerifier(by_category={"sofa": 0.5})


def test_the_detector_verifier_never_accepts_a_candidate_a_confuser_vetoes() -> None:
    from stages.planning.policy import DetectorVerifier

    verifier = DetectorVerifier(min_score=0.4, veto={"couch": ["bed"]})
    for others, accepted in (([], True), (["chair"], True), (["chair", "bed"], False)):
        p = RtnavPolicy(PolicyConfig(verifier=verifier))
        t = spun(p)
        couch = obj(7, "couch", 0.0, -2.0, score=0.9, other_labels=others)
        d = p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[couch]))
        kinds = [r["kind"] for r in d.records]
        assert (kinds.count("accept") == 1, kinds.count("veto") == 1) == (accepted, not accepted), others
        d = p.tick(view(t + 1, frontiers=[(5.0, 0.0)], objects=[couch]))
        assert "veto" not in [r["kind"] for r in d.records] and (p.target is not None) is accepted  # recorded once


def test_a_provisional_target_a_confuser_vetoes_up_close_is_dropped() -> None:
    from stages.planning.policy import DetectorVerifier

    p = RtnavPolicy(PolicyConfig(verifier=DetectorVerifier(min_score=0.5, veto={"couch": ["bed"]})))
    t = spun(p)
    d = p.tick(view(t, frontiers=[(5.0, 0.0)], objects=[obj(7, "couch", 0.0, -5.0)]))
    assert [r["kind"] for r in d.records].count("accept") == 1 and p.target_provisional
    seen_as_bed = obj(7, "couch", 0.0, -5.0, other_labels=["bed"])
    d = p.tick(view(t + 1, pose=(0.0, -2.5, 0.0), frontiers=[(5.0, 0.0)], objects=[seen_as_bed]))
    (veto,) = [r for r in d.records if r["kind"] == "veto"]
    assert veto["by"] == "bed" and p.target is None and p.phase == "explore"
    assert (veto["score"], veto["threshold"]) == (0.7, 0.5)  # over it: the veto turned the target away


def test_a_veto_names_known_categories() -> None:
    from pydantic import ValidationError

    from stages.planning.policy import DetectorVerifier

    with pytest.raises(ValidationError, match="veto: unknown categories sofa"):
        DetectorVerifier(veto={"sofa": ["bed"]})
