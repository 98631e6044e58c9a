"""The look verifiers (`look`, and `both`: the look, then the VLM), each rule on hand-made states."""

from __future__ import annotations

import math

import pytest
from pydantic import ValidationError

from pipeline.stage import received
from stages.common import messages as m
from stages.planning.policy import BothVerifier, LookVerifier, PolicyConfig, RtnavPolicy, View
from stages.planning.stage import PlannerStage
from stages.verify.messages import LookScore, LookScoresMeta
from tests.stages.builders import state

FRONTIERS = [(5.0, 0.0)]
ACCEPT, REJECT = 0.5, 0.1


def couch(oid: int = 7, z: float = -2.0, confirmed: bool = True) -> m.MapObject:
    return m.MapObject(id=oid, label="couch", score=0.7, centroid=(0.0, 0.5, z), n_views=3, confirmed=confirmed,
                       blacklisted=False, provisional=False, goal=(0.0, z))


def look(score: float, views: int, oid: int = 7, label: str = "couch") -> dict[int, LookScore]:
    return {oid: LookScore(id=oid, label=label, score=score, views=views, view_score=score, frame_id=views)}


def view(t: float, objects=(), looks=None, pose=(0.0, 0.0, 0.0), answers=()) -> View:
    return View(t, 0, "couch", pose, list(FRONTIERS), list(objects), ["couch"], None, list(answers), looks or {})


def policy(name: str = "look") -> tuple[RtnavPolicy, float]:
    verifier = (LookVerifier if name == "look" else BothVerifier)(accept=ACCEPT, reject=REJECT)
    p = RtnavPolicy(PolicyConfig(verifier=verifier, ask_choose=False))
    t = 0.0
    for k in range(14):  # the start spin, turned by hand
        p.tick(View(t, 0, "couch", (0.0, 0.0, math.radians(30) * k), [], [], ["couch"], None))
        t += 1.0
    assert p.phase == "explore"
    return p, t


def kinds(d) -> list[str]:
    return [r["kind"] for r in d.records if r["kind"] in ("accept", "reject", "look", "look_undecided", "verify")]


def test_accepted_by_the_look_and_recorded_with_its_score() -> None:
    p, t = policy()
    d = p.tick(view(t, [couch()]))  # not looked at yet: nothing
    assert p.target is None and not kinds(d)
    d = p.tick(view(t + 0.1, [couch(confirmed=False)], look(0.9, 1)))  # unconfirmed: not judged yet
    assert p.target is None and not kinds(d)
    d = p.tick(view(t + 0.2, [couch()], look(0.9, 1)))
    (acc,) = [r for r in d.records if r["kind"] == "accept"]
    assert (acc["object"], acc["look_score"], acc["point"], acc["provisional"]) == (7, 0.9, [0.0, -2.0], False)
    assert p.phase == "approach" and not d.requests  # no VLM asked


def test_undecided_waits_for_a_new_view_and_the_same_result_is_folded_once() -> None:
    p, t = policy()
    d = p.tick(view(t, [couch()], look(0.3, 1)))
    assert kinds(d) == ["look_undecided"] and p.target is None
    assert not kinds(p.tick(view(t + 0.1, [couch()], look(0.3, 1))))  # the same result: not folded again
    d = p.tick(view(t + 0.2, [couch()], look(ACCEPT, 2)))  # a new view, at the threshold: accepted
    assert kinds(d) == ["accept"] and p.target is not None
    # relabelled (a target label still): its fresh look, views counted from 1, is folded
    p, t = policy()
    p.tick(view(t, [couch()], look(0.3, 2)))
    sofa = couch().model_copy(update={"label": "sofa"})
    d = p.tick(View(t + 1, 0, "couch", (0.0, 0.0, 0.0), FRONTIERS, [sofa], ["couch", "sofa"], None, [],
                    look(0.3, 1, label="sofa")))
    assert kinds(d) == ["look_undecided"]


def test_rejections_count_and_blacklist_after_three() -> None:
    p, t = policy()
    for k in range(3):
        d = p.tick(view(t + k, [couch()], look(REJECT, k + 1)))
        (rej,) = [r for r in d.records if r["kind"] == "reject"]
        assert (rej["object"], rej["rejections"], rej["look_score"], rej["point"]) == (7, k + 1, REJECT, [0.0, -2.0])
    d = p.tick(view(t + 5, [couch()], look(0.9, 4)))  # blacklisted: never judged again
    assert p.target is None and not kinds(d) and p.verdicts[7].rejections == 3


def test_a_provisional_target_waits_for_a_look_from_up_close_then_judges_the_newest() -> None:
    p, t = policy()
    p.tick(view(t, [couch(z=-5.0)], look(0.9, 1)))
    assert p.target_provisional  # accepted from 5 m
    near = (0.0, -4.5, 0.0)
    d = p.tick(view(t + 1, [couch(z=-5.0)], look(0.9, 1), pose=near))
    assert p.target_provisional and d.goal.kind == "point"  # no new look from up close yet: it waits
    d = p.tick(view(t + 1.5, [couch(z=-5.0)], look(0.95, 2), pose=near))  # a view looked at from 0.5 m
    assert not p.target_provisional and kinds(d) == ["accept"]
    # another: the recheck rejected up close sends it back to exploring
    p, t = policy()
    p.tick(view(t, [couch(z=-5.0)], look(0.9, 1)))
    p.tick(view(t + 1, [couch(z=-5.0)], look(0.9, 1), pose=near))
    p.tick(view(t + 2, [couch(z=-5.0)], look(0.05, 2), pose=near))
    assert p.target is None and p.phase == "explore"
    # no new view ever comes: after verify_deadline_s up close the newest result is judged again
    p, t = policy()
    p.tick(view(t, [couch(z=-5.0)], look(0.9, 1)))
    p.tick(view(t + 1, [couch(z=-5.0)], look(0.9, 1), pose=near))
    p.tick(view(t + 1 + p.cfg.verify_deadline_s - 0.1, [couch(z=-5.0)], look(0.9, 1), pose=near))
    assert p.target_provisional
    p.tick(view(t + 1 + p.cfg.verify_deadline_s, [couch(z=-5.0)], look(0.9, 1), pose=near))
    assert p.target is not None and not p.target_provisional


def test_a_target_the_look_rejects_up_close_is_judged_again_by_its_next_look() -> None:
    """As the VLM's: the rejection withdraws the acceptance from afar (it stood, and an accepted
    object is not judged again), so a later look that accepts makes it the target."""
    p, t = policy()
    near = (0.0, -4.5, 0.0)
    p.tick(view(t, [couch(z=-5.0)], look(0.9, 1)))
    p.tick(view(t + 1, [couch(z=-5.0)], look(0.9, 1), pose=near))
    p.tick(view(t + 2, [couch(z=-5.0)], look(0.05, 2), pose=near))
    assert p.target is None
    d = p.tick(view(t + 3, [couch(z=-5.0)], look(0.9, 3), pose=near))
    assert kinds(d) == ["accept"] and p.target.id == 7 and not p.target_provisional


def test_both_asks_the_vlm_only_after_the_look_accepts_and_the_vlm_decides() -> None:
    p, t = policy("both")
    d = p.tick(view(t, [couch()], look(0.3, 1)))  # undecided: no question
    assert kinds(d) == ["look_undecided"] and not d.requests
    d = p.tick(view(t + 1, [couch()], look(0.05, 2)))  # a look rejection counts
    assert kinds(d) == ["reject"] and p.verdicts[7].rejections == 1 and not d.requests
    d = p.tick(view(t + 2, [couch()], look(0.8, 3)))  # the look accepts: to the VLM, nothing accepted yet
    assert kinds(d) == ["look", "verify"] and p.target is None
    (req,) = d.requests
    ans = m.VlmAnswerMeta(id=req.id, kind="verify", index=0, latency_ms=100.0, p_yes=0.2)
    d = p.tick(view(t + 3, [couch()], look(0.8, 3), answers=[ans]))
    assert kinds(d) == ["reject"] and p.verdicts[7].rejections == 2 and p.target is None  # the VLM said no
    seen_more = couch().model_copy(update={"n_views": 4})  # a new detection (the new best view's)
    assert not p.tick(view(t + 4, [couch()], look(0.8, 3))).requests  # the VLM is not asked twice on the same
    d = p.tick(view(t + 5, [seen_more], look(0.8, 4)))  # a new view: the look passes it on again
    (req,) = d.requests
    ans = m.VlmAnswerMeta(id=req.id, kind="verify", index=0, latency_ms=100.0, p_yes=0.97)
    d = p.tick(view(t + 6, [seen_more], look(0.8, 4), answers=[ans]))
    (acc,) = [r for r in d.records if r["kind"] == "accept"]
    assert acc["p_yes"] == 0.97 and p.target is not None


def test_thresholds_are_checked() -> None:
    with pytest.raises(ValidationError, match="must be under accept"):
        LookVerifier(accept=0.2, reject=0.3)
    assert PolicyConfig.model_validate({"verifier": {"name": "both"}}).verifier == BothVerifier()


def test_the_planner_stage_reads_the_lookers_results_and_requires_them() -> None:
    planner = PlannerStage.for_test({"policy": {"verifier": {"name": "look", "accept": ACCEPT, "reject": REJECT},
                                                "ask_choose": False}}, dims={"F": 8})
    assert planner.ctx.reads["look_scores"] is not None
    assert PlannerStage.ports(planner.ctx.params)[0]["look_scores"].required
    assert not PlannerStage.ports(PlannerStage.Params())[0]["look_scores"].required  # the vlm verifier's: optional
    objs = received({}, m.ObjectsMeta(index=0, episode="e", objects=[couch()], total=1, target_labels=["couch"],
                                      vocabulary="coco"))
    looks = received({}, LookScoresMeta(index=0, episode="e", objects=list(look(0.9, 1).values())))
    for step in range(16):  # the start spin turned by hand, then the look folded
        st = state(step, pose=(0.0, 0.0, math.radians(30) * step, 0.0))
        planner.step({"state": st, "frontiers": None, "objects": objs, "nav_status": None, "look_scores": looks})
    (acc,) = [r for r in planner.records if r["kind"] == "accept"]
    assert (acc["object"], acc["look_score"]) == (7, 0.9)
