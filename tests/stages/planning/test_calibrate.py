"""Calibration labels each verification by the run's true goals and finds the threshold."""

from __future__ import annotations

import json
from pathlib import Path

from stages.planning.calibrate import labelled, main, threshold_table


def test_labels_thresholds_and_the_recommendation(tmp_path: Path, capsys) -> None:
    (tmp_path / "episodes.jsonl").write_text(json.dumps({"goal_objects": [[1.0, 1.0]], "goal_radius_m": 1.0}) + "\n")
    rows = [{"index": 0, "kind": "accept", "p_yes": 0.7, "point": [1.2, 1.0]},  # the target
            {"index": 0, "kind": "reject", "p_yes": 0.55, "point": [5.0, 5.0]},  # not
            {"index": 0, "kind": "accept", "p_yes": 0.65, "point": [4.0, 1.0]},  # not, but accepted
            {"index": 0, "kind": "frontier"}]
    (tmp_path / "decisions.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    pairs = labelled(tmp_path)
    assert pairs == [(0.7, True), (0.55, False), (0.65, False)]
    t = {r["threshold"]: r for r in threshold_table(pairs, [0.5, 0.6, 0.68])}
    assert t[0.5]["precision"] == 1 / 3 and t[0.68]["precision"] == 1.0 and t[0.68]["recall"] == 1.0
    assert main([str(tmp_path), "--precision", "0.9"]) == 0
    assert "lowest threshold with precision >= 0.90: 0.66" in capsys.readouterr().out
    assert main([str(tmp_path / "nope")]) == 2
