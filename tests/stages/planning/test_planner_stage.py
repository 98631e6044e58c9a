"""The planner stage on plain messages: every request of a step goes out in that step, the
synonyms step ranks the vocabulary the detector reports in, and the episode's figures are the ones
only the planner knows."""

from __future__ import annotations

import numpy as np

from pipeline.stage import received
from stages.common import messages as m
from stages.planning.policy import RtnavPolicy
from stages.planning.stage import PlannerStage
from tests.stages.builders import state


def frontiers(points: list[tuple[float, float]]):
    arr = np.zeros((8, 2))
    arr[: len(points)] = points
    return received({"waypoints": arr}, m.FrontiersMeta(index=0, episode="e", n=len(points),
                                                        lengths_m=[1.0] * len(points), total=len(points)))


def objects(objs: list[m.MapObject], vocabulary: str = "coco"):
    return received({}, m.ObjectsMeta(index=0, episode="e", objects=objs, total=len(objs), target_labels=["couch"],
                                      vocabulary=vocabulary))


def couch(oid: int, x: float, z: float) -> m.MapObject:
    return m.MapObject(id=oid, label="couch", score=0.7, centroid=(x, 0.5, z), n_views=3, confirmed=True,
                       blacklisted=False, provisional=False, goal=(x, z))


def inputs(step: int, fr=None, ob=None, answers=()):
    return {"state": state(step), "frontiers": fr, "objects": ob, "nav_status": None, "vlm_answers": list(answers)}


def test_every_request_of_a_step_goes_out_in_that_step() -> None:
    planner = PlannerStage.for_test(dims={"F": 8})
    for step in range(14):  # the start spin, turned by hand: 30 deg a state
        st = inputs(step)
        st["state"].arrays["pose"][2] = np.radians(30) * step
        planner.step(st)
    out = planner.step(inputs(20, frontiers([(0.0, -2.0), (3.0, 0.0)]), objects([couch(1, 0.0, -3.0),
                                                                                couch(2, 2.0, 1.0)])))
    kinds = sorted(o.meta.kind for o in out["vlm_requests"])
    assert kinds == ["choose", "verify", "verify"]  # one frontier choice, both couches: one step, no queue


def test_synonyms_rank_the_detectors_vocabulary() -> None:
    planner = PlannerStage.for_test(dims={"F": 8})
    ranked: list[tuple[str, list[str]]] = []

    class Fake:
        def __init__(self, name: str) -> None:
            self.name = name

        def __call__(self, aliases: list[str]) -> list[str]:
            ranked.append((self.name, aliases))
            return ["bench"]

    planner.rankers = {"coco": Fake("coco"), "categories": Fake("categories")}
    assert planner._rank(["sofa"]) == [] and ranked == []  # no objects yet: the vocabulary is unknown
    planner.step(inputs(1, ob=objects([], vocabulary="categories")))
    assert planner._rank(["sofa"]) == ["bench"] and ranked == [("categories", ["sofa"])]


def test_the_episode_figures_are_the_planners_own() -> None:
    planner = PlannerStage.for_test(dims={"F": 8})
    req = planner.step(inputs(1))  # the first state: the spin; no request without a frontier
    assert "vlm_requests" not in req
    answer = m.VlmAnswerMeta(id=99, kind="choose", index=0, latency_ms=5.0, choice=0)
    planner.step(inputs(2, answers=[received({}, answer)]))  # an answer to nothing asked: dropped, not counted
    planner.teardown()
    ((table, row),) = planner.ctx.rows
    assert table == "episodes" and row == {"key": 0, "planner_requests": {}, "planner_pictures": {},
                                           "planner_ignored": {}}


def test_a_synonyms_proposal_waits_for_the_detectors_vocabulary() -> None:
    planner = PlannerStage.for_test(dims={"F": 8})
    ranked: list[list[str]] = []
    planner.rankers = {"categories": lambda aliases: ranked.append(aliases) or ["bench"]}
    planner.policy = RtnavPolicy(planner.policy.cfg, planner._rank)
    (ask,) = planner.step(inputs(1))["vlm_requests"]  # the proposal, asked at the episode's start
    proposal = received({}, m.VlmAnswerMeta(id=ask.meta.id, kind="synonyms", index=0, latency_ms=5.0,
                                            synonyms=["sofa"]))
    out = planner.step(inputs(2, answers=[proposal]))  # no detection yet: the vocabulary is unknown
    assert ranked == [] and "vlm_requests" not in out
    out = planner.step(inputs(3, ob=objects([], vocabulary="categories")))  # now it is: ranked, confirmed next
    assert ranked == [["sofa"]] and [o.meta.candidates for o in out["vlm_requests"]] == [["bench"]]


def test_a_veto_label_the_detector_never_reports_is_named_once_its_vocabulary_is_known(caplog) -> None:
    verifier = {"name": "detector", "veto": {"chair": ["bed", "sofa"], "toilet": ["snk"]}}  # COCO says couch, sink
    planner = PlannerStage.for_test({"policy": {"verifier": verifier}}, dims={"F": 8})
    with caplog.at_level("WARNING", logger="rtnav.test"):
        planner.step(inputs(1, ob=objects([], vocabulary="coco")))
        planner.step(inputs(2, ob=objects([], vocabulary="coco")))  # the same vocabulary: said once
    warned = [r.getMessage() for r in caplog.records if "verifier.veto" in r.getMessage()]
    assert warned == ["verifier.veto: 'snk', 'sofa' never reported by the detector (vocabulary coco): "
                      "those vetoes cannot apply"]
    caplog.clear()
    planner = PlannerStage.for_test({"policy": {"verifier": {"name": "detector", "veto": {"chair": ["bed"]}}}},
                                    dims={"F": 8})
    with caplog.at_level("WARNING", logger="rtnav.test"):
        planner.step(inputs(1, ob=objects([], vocabulary="coco")))
        planner.step(inputs(2, ob=objects([], vocabulary="open")))  # an open vocabulary may report anything
    assert not [r for r in caplog.records if "verifier.veto" in r.getMessage()]
