"""Calibration labels each verification by the run's true goals and finds the threshold."""

from __future__ import annotations

import json
from pathlib import Path

from tools.calibrate import labelled, main, per_object, threshold_table


def test_labels_thresholds_and_the_recommendation(tmp_path: Path, capsys) -> None:
    (tmp_path / "episodes.jsonl").write_text(json.dumps({"goal_objects": [[1.0, 1.0]], "goal_radius_m": 1.0}) + "\n")
    rows = [{"index": 0, "kind": "accept", "p_yes": 0.7, "point": [1.2, 1.0], "object": 1},  # the target
            {"index": 0, "kind": "reject", "p_yes": 0.55, "point": [5.0, 5.0], "object": 2},  # not
            {"index": 0, "kind": "accept", "p_yes": 0.65, "point": [4.0, 1.0], "object": 3},  # not, but accepted
            {"index": 0, "kind": "reject", "p_yes": 0.6, "point": [1.1, 1.0], "object": 1},  # the target, asked again
            {"index": 0, "kind": "frontier"}]
    (tmp_path / "decisions.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    rows3 = labelled(tmp_path)
    pairs = [(p, y) for p, y, _ in rows3]
    assert pairs == [(0.7, True), (0.55, False), (0.65, False), (0.6, True)]
    objects = per_object(rows3)
    assert sorted(objects) == [(0.55, False), (0.65, False), (0.7, True)]  # object 1: its best answer
    t = {r["threshold"]: r for r in threshold_table(pairs, [0.5, 0.6, 0.68], objects)}
    assert t[0.5]["precision"] == 0.5 and t[0.68]["precision"] == 1.0 and t[0.68]["recall"] == 0.5
    assert t[0.6]["objects_true"] == 1 and t[0.6]["objects_false"] == 1
    assert main([str(tmp_path), "--precision", "0.9"]) == 0
    out = capsys.readouterr().out
    assert "lowest threshold with precision >= 0.90: 0.66" in out
    assert "highest threshold accepting every true object: 0.70" in out
    assert main([str(tmp_path / "nope")]) == 2


def test_runs_without_false_candidates_say_so(tmp_path: Path, capsys) -> None:
    (tmp_path / "episodes.jsonl").write_text(json.dumps({"goal_objects": [[1.0, 1.0]], "goal_radius_m": 1.0}) + "\n")
    (tmp_path / "decisions.jsonl").write_text(json.dumps({"index": 0, "kind": "reject", "p_yes": 0.634,
                                                          "point": [1.0, 1.0], "object": 4}) + "\n")
    assert main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "precision cannot be measured" in out and "every true object: 0.63" in out
