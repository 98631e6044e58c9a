"""The calibration's arithmetic: acceptances per threshold, the choice under a precision floor, the
look-then-VLM pairs, and that no answer is never an acceptance."""

from __future__ import annotations

from pathlib import Path

import pytest

from stages.planning.calibrate import accepted_counts, choose, held_out, main, per_category, sweep, sweep_both
from stages.planning.calibration_set import Candidate

TRUTH = [True, True, True, False, False]


def test_an_unanswered_candidate_is_never_accepted() -> None:
    assert accepted_counts([None, 0.9, None, None, 0.1], TRUTH, 0.0) == (1, 1)


@pytest.mark.parametrize(("scores", "wanted", "threshold", "recall"), [
    ([0.9, 0.8, 0.3, 0.7, 0.2], 0.9, 0.8, 2 / 3),  # 0.7 lets a false one in: precision 2/3
    ([0.9, 0.8, 0.3, 0.7, 0.2], 0.6, 0.3, 1.0),  # 3 of 4 at 0.3 (0.75 >= 0.6), every target
    ([0.9, 0.8, 0.6, 0.1, 0.2], 0.9, 0.6, 1.0),  # a clean cut: the highest recall, the higher threshold
])
def test_the_chosen_threshold_has_the_best_recall_at_the_wanted_precision(scores: list[float], wanted: float,
                                                                          threshold: float, recall: float) -> None:
    chosen = choose(sweep(scores, TRUTH), wanted)
    assert chosen is not None and chosen["threshold"] == threshold and chosen["recall"] == pytest.approx(recall)
    lo, hi = chosen["precision_ci"]
    assert lo <= chosen["precision"] <= hi


def test_no_threshold_when_the_wanted_precision_is_out_of_reach() -> None:
    assert choose(sweep([0.1, 0.2, 0.3, 0.9, 0.8], TRUTH), 0.9) is None


def test_both_in_turn_accepts_only_what_the_look_and_the_vlm_both_accept() -> None:
    look = [0.9, 0.9, 0.2, 0.9, 0.1]
    vlm = [0.7, 0.7, 0.9, 0.2, 0.9]  # the VLM alone would accept the 5th (false) with the 3rd
    chosen = choose(sweep_both(look, vlm, TRUTH), 0.9)
    assert chosen is not None and (chosen["accepted_true"], chosen["accepted_false"]) == (3, 0)
    assert chosen["threshold_look"] == 0.2 and chosen["threshold_vlm"] == 0.7  # the 4th and 5th kept out


def test_a_reported_split_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--episodes", "data/objectnav/val_mini/val_mini.json.gz"]) == 2
    assert "never on a reported split" in capsys.readouterr().err


def test_a_candidate_is_what_stands_where_it_lies() -> None:
    from types import SimpleNamespace

    from stages.planning.calibration_set import radius_of, what_is_there
    from stages.sim.scene import SceneObject

    couch = SceneObject(1, "couch", "sofa", "m1", 0, (0.0, 0.0, 0.0), 0.0, (2.0, 0.8, 0.8))
    chair = SceneObject(2, "chair", "chair", "m2", 0, (3.0, 0.0, 0.0), 0.0, (0.5, 0.9, 0.5))
    scene = SimpleNamespace(objects=[couch, chair])
    assert radius_of(couch) == pytest.approx((2.0 ** 2 + 0.8 ** 2) ** 0.5 / 2 + 0.3)
    assert what_is_there(scene, 1.0, 0.3) is couch  # within the couch's half diagonal + 0.3 m
    assert what_is_there(scene, 3.2, 0.1) is chair
    assert what_is_there(scene, 1.8, 1.5) is None  # between them: nothing of the scene's objects


def test_a_category_with_enough_candidates_gets_its_own_threshold_the_others_the_global_one() -> None:
    def cand(category: str, score: float, truth: bool) -> Candidate:
        return Candidate("s", category, category, score, 1, (0, 0, 0), (0, 0), 1.0, (0, 0, 1, 1), 0, truth=truth)
    # chairs: a false one at 0.6 (their own cut is above it); tvs: 2 candidates, too few for their own
    cands = [cand("chair", s, y) for s, y in ((0.9, True), (0.8, True), (0.7, True), (0.6, False), (0.3, False))]
    cands += [cand("tv", 0.5, True), cand("tv", 0.45, False)]
    result = per_category([c.score for c in cands], cands, 0.9, fallback=0.4, min_candidates=5)
    assert result["thresholds"] == {"chair": 0.7}
    assert result["categories"]["tv"]["chosen"] is None and result["categories"]["tv"]["candidates"] == 2
    pooled = result["pooled"]  # chairs at 0.7, tvs at the global 0.4: the false tv gets in
    assert (pooled["accepted_true"], pooled["accepted_false"]) == (4, 1)


def test_the_two_rules_are_judged_on_scenes_held_out_of_their_choice() -> None:
    def cand(scene: str, category: str, score: float, truth: bool) -> Candidate:
        return Candidate(scene, category, category, score, 1, (0, 0, 0), (0, 0), 1.0, (0, 0, 1, 1), 0, truth=truth)
    # in each of 5 scenes: true chairs at 0.8 and 0.7, a false one at 0.6; true tvs at 0.5 and 0.45.
    # One threshold for both must keep the false chairs out (0.7: no tv); each its own takes the tvs too.
    cands = [c for k in range(5) for c in (cand(f"s{k}", "chair", 0.8, True), cand(f"s{k}", "chair", 0.7, True),
                                           cand(f"s{k}", "chair", 0.6, False), cand(f"s{k}", "tv", 0.5, True),
                                           cand(f"s{k}", "tv", 0.45, True))]
    rules = held_out([c.score for c in cands], cands, 0.9, folds=5, min_candidates=5)
    assert (rules["global"]["accepted_true"], rules["global"]["accepted_false"]) == (10, 0)
    assert (rules["per_category"]["accepted_true"], rules["per_category"]["accepted_false"]) == (20, 0)
    # a false tv in one scene only: the fold that holds it chose its tvs' threshold (0.45) without it, so
    # it gets in there (what an in-sample figure hides)
    cands.append(cand("s0", "tv", 0.47, False))
    rules = held_out([c.score for c in cands], cands, 0.9, folds=5, min_candidates=5)
    assert rules["per_category"]["accepted_false"] == 1


def test_a_confuser_is_a_label_that_marks_false_candidates_and_few_targets() -> None:
    from stages.planning.calibrate import vetoes

    def cand(scene: str, category: str, truth: bool, *others: str) -> Candidate:
        return Candidate(scene, category, category, 0.8, 1, (0, 0, 0), (0, 0), 1.0, (0, 0, 1, 1), 0,
                         other_labels=list(others), truth=truth)
    # sinks mark 3 false toilets and 0 true; vases mark 3 false plants and 2 true ones (40%); benches 2
    cands = [cand(f"s{k}", "toilet", False, "sink") for k in range(3)] + [cand("s0", "toilet", True)]
    cands += [cand(f"s{k}", "plant", False, "vase") for k in range(3)] + [cand("s1", "plant", True, "vase")] * 2
    cands += [cand(f"s{k}", "chair", False, "bench") for k in range(2)]
    assert vetoes(cands) == {"toilet": ["sink"]}
    # held out, each fold's vetoes chosen on the other scenes: one sink-marked toilet per scene leaves 2
    # in each fold's choice, too few; two per scene leave 4, and all 6 are vetoed where they are held out
    rules = held_out([c.score for c in cands], cands, 0.0, folds=3, min_candidates=100)  # all accepted
    assert rules["per_category_veto"]["accepted_false"] == rules["per_category"]["accepted_false"] == 8
    more = cands + [cand(f"s{k}", "toilet", False, "sink") for k in range(3)]  # 6: each fold's training has 4
    rules = held_out([c.score for c in more], more, 0.0, folds=3, min_candidates=100)
    assert rules["per_category"]["accepted_false"] - rules["per_category_veto"]["accepted_false"] == 6


def test_a_set_kept_without_its_frames_is_read_from_its_cached_scores(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    import dataclasses
    import json

    cands = [Candidate("s", "tv", "tv", s, 1, (0, 0, 0), (0, 0), 1.0, (0, 0, 1, 1), 0, truth=y)
             for s, y in ((0.9, True), (0.8, True), (0.3, False))]
    (tmp_path / "candidates.jsonl").write_text("".join(json.dumps(dataclasses.asdict(c)) + "\n" for c in cands))
    (tmp_path / "set.json").write_text(json.dumps({"scenes": ["s"], "runner": "fast-320"}))
    assert main(["--set", str(tmp_path), "--verifiers", "detector"]) == 0  # no frames.npz: none needed
    assert "threshold 0.800: precision 1.00" in capsys.readouterr().out
    assert main(["--set", str(tmp_path), "--verifiers", "look"]) == 2  # the look would need the pictures
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "frames.npz: absent" in err
    assert main(["--set", str(tmp_path), "--verifiers", "detector", "--runner", "fast-320"]) == 0
    capsys.readouterr()
    assert main(["--set", str(tmp_path), "--verifiers", "detector", "--runner", "reference"]) == 2  # not its runner
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--runner reference (reference): the set in" in err and "built by fast-320" in err
