"""bench.cascade: proposals kept by the look, a proposal looked at once, and the JSON's shape."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench.cascade import cascade_scores, confirmed, frame_cascade_scores, main, readout_scores, scaled
from bench.perception import CATEGORIES, label_map
from bench.perception_set import render_set
from stages.detect.base import Detections
from stages.detect.centernet import CenterNetDetector
from stages.sim.assets.catalogue import load_catalogue
from stages.sim.render import LIT

pytestmark = pytest.mark.slow


def test_a_proposal_is_kept_when_its_look_reaches_accept() -> None:
    det = Detections(np.array([[0, 0, 10, 10], [5, 5, 20, 20], [1, 1, 2, 2]], np.float32),
                     np.array([0.5, 0.4, 0.3], np.float32), ["couch", "bed", "couch"])
    kept = confirmed(det, [0.2, 0.1, 0.177], 0.177)
    assert kept.labels == ["couch", "couch"] and kept.scores.tolist() == pytest.approx([0.5, 0.3])
    assert len(confirmed(det, [0.0, 0.0, 0.0], 0.1)) == 0
    assert scaled({3: 0.4, 7: 0.2}, 0.5) == {3: 0.2, 7: 0.1}


def test_weaker_proposals_and_a_lower_accept_keep_more_and_each_is_looked_at_once() -> None:
    samples = render_set(load_catalogue(), seeds=(101,), shading=LIT)[:4]
    looked: list[tuple] = []

    def look(s, box, label) -> float:
        looked.append((id(s), box, label))
        return 0.2

    got = cascade_scores(samples, CenterNetDetector(runner="fast-320"), look, label_map(), [1.0, 0.5], [0.1, 0.3])
    assert len(looked) == len(set(looked)) > 0
    for c in CATEGORIES:
        found = {k: v[c].true_pos + v[c].false_pos for k, v in got.items()}
        assert found[(1.0, 0.3)] == found[(0.5, 0.3)] == 0  # every look 0.2: nothing reaches 0.3
        assert found[(1.0, 0.1)] <= found[(0.5, 0.1)]  # a lower threshold proposes a superset
        assert len({v[c].truths for v in got.values()}) == 1  # the same objects in every case


def test_quick_json_names_every_case_and_category(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--json", "--quick", "--runner", "fast-320", "--factors", "1", "--accepts", "0.177"]) == 0
    doc = json.loads(capsys.readouterr().out)
    cases = {r["case"] for r in doc["results"]}
    assert cases == {"fast-320 alone", "reference alone", "fast-320 x1 + look >= 0.177",
                     next(k for k in cases if k.startswith("fast-320 x1 -> reference frame ("))}
    assert all({r["category"] for r in doc["results"] if r["case"] == k} == set(CATEGORIES) for k in cases)
    assert doc["look"]["runner"] == "reference"


def test_a_bad_grid_is_a_one_line_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["--factors", "1,x"])
    assert e.value.code == 2 and "expected comma-separated numbers, not '1,x'" in capsys.readouterr().err


def test_the_framewise_cascade_is_the_careful_runner_where_the_proposer_proposes() -> None:
    samples = render_set(load_catalogue(), seeds=(101,), shading=LIT)[:4]
    fast = CenterNetDetector(runner="fast-320")
    got, ran = frame_cascade_scores(samples, fast, fast, label_map(), [1.0, 0.5])
    assert 0 < ran[1.0] <= ran[0.5] <= 1
    for c in CATEGORIES:  # the proposer as its own careful runner: exactly its own readout
        alone = readout_scores(samples, fast, label_map())[c]
        assert (got[1.0][c].true_pos, got[1.0][c].false_pos) == (alone.true_pos, alone.false_pos)
