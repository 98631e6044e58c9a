"""The synchronous baselines' planner rules on plain messages: the detector verifier accepts by the
detector's score, `ask_choose: false` leaves the frontier to the score, `per_frame` decides once per
mapper frame (the goal stamped with it), and `blocking` waits for the VLM's answers and decides
from them."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from pipeline.stage import received
from stages.common import messages as m
from stages.planning.policy import DetectorVerifier, PolicyConfig, RtnavPolicy, View
from stages.planning.stage import PlannerParams, PlannerStage
from tests.stages.builders import state


def couch(oid: int, x: float, z: float, score: float = 0.7, n_views: int = 3) -> m.MapObject:
    return m.MapObject(id=oid, label="couch", score=score, centroid=(x, 0.5, z), n_views=n_views,
                       confirmed=n_views >= 3, blacklisted=False, provisional=False, goal=(x, z))


def view(t: float, frontiers=(), objects=(), pose=(0.0, 0.0, 0.0), answers=()) -> View:
    return View(t, 0, "couch", pose, list(frontiers), list(objects), ["couch"], None, list(answers))


def light_policy(min_score: float = 0.5) -> RtnavPolicy:
    p = RtnavPolicy(PolicyConfig(verifier=DetectorVerifier(min_score=min_score), ask_choose=False))
    for k in range(14):  # the start spin
        p.tick(view(float(k), pose=(0.0, 0.0, math.radians(30) * k)))
    return p


def test_the_detector_verifier_accepts_by_score_without_asking() -> None:
    p = light_policy(min_score=0.5)
    d = p.tick(view(20.0, frontiers=[(0.0, -2.0), (3.0, 0.0)], objects=[couch(1, 1.0, -2.0, score=0.4)]))
    assert d.requests == [] and p.target is None  # below min_score: not accepted, and no VLM asked
    assert d.goal.kind == "point" and "fallback" in d.goal.reason  # the score chose the frontier
    d = p.tick(view(21.0, frontiers=[(0.0, -2.0)], objects=[couch(1, 1.0, -2.0, score=0.6)]))
    assert d.requests == [] and p.target is not None and p.target.id == 1 and not p.target_provisional
    assert any(r["kind"] == "accept" and r["reason"] == "detector score 0.60" for r in d.records)
    d = p.tick(view(22.0, frontiers=[(0.0, -2.0)], objects=[couch(1, 1.0, -2.0, score=0.6)]))
    assert d.goal.kind == "point" and d.goal.reason == "approach couch"


def test_the_detector_verifier_needs_a_confirmed_object_and_rechecks_up_close() -> None:
    p = light_policy(min_score=0.0)
    p.tick(view(20.0, frontiers=[(0.0, -2.0)], objects=[couch(1, 0.0, -4.0, n_views=2)]))
    assert p.target is None  # 2 views: not confirmed yet
    p.tick(view(21.0, frontiers=[(0.0, -2.0)], objects=[couch(1, 0.0, -4.0)]))
    assert p.target is not None and p.target_provisional  # accepted from 4 m: provisional
    p.tick(view(22.0, frontiers=[(0.0, -2.0)], objects=[couch(1, 0.0, -4.0)], pose=(0.0, -1.5, 0.0)))
    assert p.target is not None and not p.target_provisional  # judged again within 3 m


def frame_inputs(step: int, frame: int, fr_frame: int | None = None, answers=(), objs=()):
    fr = np.zeros((8, 2))
    fr[:2] = [(0.0, -2.0), (3.0, 0.0)]
    frontiers = received({"waypoints": fr}, m.FrontiersMeta(index=0, episode="e", n=2, lengths_m=[1.0, 1.0],
                                                             total=2), frame_id=frame if fr_frame is None else fr_frame)
    objects = received({}, m.ObjectsMeta(index=0, episode="e", objects=list(objs), total=len(objs),
                                         target_labels=["couch"], vocabulary="coco"), frame_id=frame)
    st = state(step)
    st.arrays["pose"][2] = math.radians(30) * min(step, 13)  # the start spin turned by hand
    return {"state": st, "frontiers": frontiers, "objects": objects, "nav_status": None,
            "vlm_answers": list(answers)}


def test_per_frame_decides_once_per_frame_stamped_with_it() -> None:
    planner = PlannerStage.for_test({"per_frame": True}, dims={"F": 8})
    out = planner.step(frame_inputs(0, 0))
    assert out["goal"].frame_id == 0 and out["goal"].meta.kind == "spin"
    assert planner.step(frame_inputs(1, 0)) is None  # the same frame again: no second decision
    outs = [planner.step(frame_inputs(k, k)) for k in range(1, 15)]
    assert [o["goal"].frame_id for o in outs] == list(range(1, 15))
    assert planner.frames == 15 and planner.mismatches == 0
    planner.step(frame_inputs(15, 15, fr_frame=14))
    assert planner.mismatches == 1  # frontiers of another frame: counted


def spin_until_asked(planner: PlannerStage) -> tuple[int, dict]:
    """Frames of the start spin until a decision asks the VLM (the spin done: a frontier to choose)."""
    for k in range(20):
        out = planner.step(frame_inputs(k, k))
        if out and out.get("vlm_requests"):
            return k, out
    raise AssertionError("no question asked")


def test_blocking_waits_for_the_answers_and_decides_from_them() -> None:
    planner = PlannerStage.for_test({"per_frame": True, "blocking": True}, dims={"F": 8},
                                    rate_hz=30)  # a timer: the answers come in between frames
    k, out = spin_until_asked(planner)
    (req,) = out["vlm_requests"]
    assert req.meta.kind == "choose" and "goal" not in out  # no goal: the robot waits for the answer
    assert planner.step(frame_inputs(k + 1, k)) is None  # still waiting: no answer yet
    chosen = [tuple(p) for p in req.meta.points].index((3.0, 0.0))  # not the fallback's (0, -2), ahead
    ans = m.VlmAnswerMeta(id=req.meta.id, kind="choose", index=0, latency_ms=900.0, choice=chosen)
    out = planner.step(frame_inputs(k + 2, k, answers=[received({}, ans)]))
    goal = out["goal"]
    assert goal.frame_id == k and goal.meta.reason == "VLM choice" and (goal.meta.x, goal.meta.z) == (3.0, 0.0)
    assert planner.wait_s > 0


def test_blocking_gives_up_waiting_when_the_question_expires() -> None:
    planner = PlannerStage.for_test({"per_frame": True, "blocking": True,
                                     "policy": {"choose_deadline_s": 0.01, "answer_grace_s": 0.0}},
                                    dims={"F": 8}, rate_hz=30)
    k, out = spin_until_asked(planner)
    assert "goal" not in out
    time.sleep(0.03)  # past the deadline: the question is forgotten, the fallback frontier stands
    out = planner.step(frame_inputs(k + 1, k))
    assert out["goal"].frame_id == k and out["goal"].meta.kind == "point"


def test_blocking_needs_per_frame() -> None:
    with pytest.raises(ValueError, match="per_frame"):
        PlannerParams(blocking=True)


def test_the_sim_clock_runs_the_policy_and_deadlines_go_out_on_the_context_clock() -> None:
    planner = PlannerStage.for_test({"per_frame": True, "blocking": True, "policy_clock": "sim"}, dims={"F": 8},
                                    rate_hz=30)
    k, out = spin_until_asked(planner)
    (req,) = out["vlm_requests"]
    ahead_s = (req.meta.deadline_ns - time.monotonic_ns()) / 1e9  # the VLM stage's clock
    assert 3.0 < ahead_s <= PolicyConfig().choose_deadline_s
    assert planner.records[-1]["t"] == round(k / 30, 3)  # decided at the frame's sim time (the builder's step / 30)
