"""Open vocabulary by MiniLM embeddings over the COCO labels CenterNet names."""

from __future__ import annotations

import pytest

from stages.detect.centernet import COCO_LABELS
from stages.detect.vocab import match_labels, phrases


@pytest.mark.parametrize(("target", "label"), [("sofa", "couch"), ("television", "tv"), ("houseplant", "potted plant"),
                                               ("tv_monitor", "tv"), ("plant", "potted plant"), ("toilet", "toilet"),
                                               ("bed", "bed"), ("chair", "chair")])
def test_goal_names_find_their_coco_label(target: str, label: str) -> None:
    m = match_labels(target, COCO_LABELS)
    assert m.labels[0] == label
    assert m.matched


def test_a_close_second_is_not_taken() -> None:
    m = match_labels("sofa", COCO_LABELS)
    assert m.labels == ("couch",)
    assert m.similarity["chair"] > 0.5  # similar, but far behind couch


@pytest.mark.parametrize("target", ["bathtub", "fireplace", "counter"])
def test_unmatched_targets_are_reported_as_such(target: str) -> None:
    m = match_labels(target, COCO_LABELS)
    assert not m.matched and m.labels == ()


def test_phrases_expand_underscores_and_synonyms() -> None:
    assert phrases("tv_monitor")[0] == "tv monitor"
    assert "television" in phrases("tv_monitor")
    assert phrases("Lamp") == ["lamp"]
