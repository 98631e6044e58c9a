"""Each failed episode's class from hand-made rows and decisions: wrong object, short, explored with
what became of its target; relabelled stops counted; a run whose files disagree is one error line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tools.why_failed import main, run_failures


def _row(eid: str, success: bool, end: str, dtg: float = 2.0) -> dict:
    return {"episode_id": eid, "object_category": "chair", "success": success, "end_reason": end, "dtg_m": dtg,
            "goal_objects": [[0.0, 0.0]], "goal_radius_m": 0.8}


def _accept(index: int, point: list[float]) -> dict:
    return {"index": index, "kind": "accept", "reason": "detector score 0.44", "distance_m": 1.6, "point": point}


def _stop(index: int, end: str, label: str = "chair", accepted: str = "chair") -> dict:
    return {"index": index, "kind": "stop", "reason": "within 0.49 m", "end_reason": end, "label": label,
            "accepted_label": accepted}


def _write(run: Path, rows: list[dict], decisions: list[dict], objects: list[dict] | None = None) -> Path:
    run.mkdir()
    (run / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (run / "decisions.jsonl").write_text("".join(json.dumps(d) + "\n" for d in decisions))
    if objects is not None:
        (run / "objects.jsonl").write_text("".join(json.dumps(o) + "\n" for o in objects))
    return run


def test_failures_classified(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows = [_row("0-0", True, "stop: found", 0.05), _row("0-3", False, "stop: found"),
            _row("0-6", False, "stop: found", 0.2), _row("0-9", False, "stop: explored")]
    decisions = [{"index": 0, "kind": "episode"}, _accept(0, [0.5, 0.0]), _stop(0, "found"),
                 {"index": 3, "kind": "episode"}, _accept(3, [3.0, 4.0]), _stop(3, "found", "bench", "chair"),
                 {"index": 6, "kind": "episode"}, _accept(6, [0.0, 0.7]), _stop(6, "found"),
                 {"index": 9, "kind": "episode"}, _accept(9, [0.1, 0.0]), {"index": 9, "kind": "target_stuck"},
                 {"index": 9, "kind": "stop", "reason": "no reachable frontier left", "end_reason": "explored"}]
    run = _write(tmp_path / "run", rows, decisions)
    got, failures, relabelled = run_failures(run)
    assert len(got) == 4 and relabelled == 1
    assert [(f.episode, f.kind) for f in failures] == [("0-3", "wrong object"), ("0-6", "short"), ("0-9", "explored")]
    assert "chair -> bench" in failures[0].why and "5.0 m from the nearest chair" in failures[0].why
    assert "0.20 m from the success region" in failures[1].why
    assert "1 accepted (target_stuck x1)" in failures[2].why
    assert main([str(run)]) == 0
    assert "1 of 4 succeeded; failed: wrong object x1, short x1, explored x1" in capsys.readouterr().out


def test_a_run_whose_files_disagree_is_one_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = _write(tmp_path / "run", [_row("0-0", False, "timeout")], [])
    assert main([str(run)]) == 2
    assert capsys.readouterr().err.strip() == f"error: {run}: 1 episode rows but decisions for 0 episodes"
    assert main([str(tmp_path / "nope")]) == 2


def test_an_eval_folder_is_read_run_by_run_with_a_total(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    runs = tmp_path / "eval" / "rtnav" / "real"
    runs.mkdir(parents=True)
    (runs / "episodes").mkdir()  # the pictures' folder: no run
    _write(runs / "r0000", [_row("0-0", True, "stop: found", 0.05)],
           [{"index": 0, "kind": "episode"}, _accept(0, [0.5, 0.0]), _stop(0, "found")])
    _write(runs / "r0001", [_row("0-1", False, "stop: found", 0.2)],
           [{"index": 1, "kind": "episode"}, _accept(1, [0.0, 0.7]), _stop(1, "found")])
    other = tmp_path / "eval" / "seq" / "real"
    other.mkdir(parents=True)
    _write(other / "r0000", [_row("0-0", False, "stop: found", 0.2)],
           [{"index": 0, "kind": "episode"}, _accept(0, [0.0, 0.7]), _stop(0, "found")])
    assert main([str(tmp_path / "eval")]) == 0
    out = [ln for ln in capsys.readouterr().out.splitlines() if not ln.startswith(" ")]
    assert [ln.split(":")[0] for ln in out] == [str(runs / "r0000"), str(runs / "r0001"), str(other / "r0000"),
                                                str(runs)]  # a total per agent and mode, not pooled
    assert out[-1] == f"{runs}: all 2 runs: 1 of 2 succeeded; failed: short x1; stops at a relabelled object: 0"
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: {tmp_path / 'empty'}: no run folder (episodes.jsonl) in it or under it"


def test_what_the_object_graph_held_of_an_unaccepted_target(tmp_path: Path) -> None:
    def graph_obj(label: str, x: float, score: float) -> dict:
        return {"label": label, "score": score, "centroid": [x, 0.5, 0.0], "confirmed": True}
    rows = [{**_row("1-4", False, "stop: explored"), "object_category": "plant"},
            {**_row("1-5", False, "timeout"), "object_category": "tv"}]
    decisions = [{"index": 5, "kind": "episode"}, {"index": 4, "kind": "episode"}]  # joined by index, not order
    objects = [{"index": 4, "episode": "1-4", "objects": [graph_obj("potted plant", 0.2, 0.38),
                                                           graph_obj("potted plant", 6.0, 0.30)]},
               {"index": 5, "episode": "1-5", "objects": [graph_obj("chair", 0.0, 0.9)]}]
    _, (plant, tv), _ = run_failures(_write(tmp_path / "run", rows, decisions, objects))
    assert plant.kind == "explored" and "2 objects as potted plant (confirmed 2, best score 0.38), 1 at a goal " \
        "object (best 0.38)" in plant.why
    assert tv.kind == "timeout" and "no object labelled tv in the graph" in tv.why
