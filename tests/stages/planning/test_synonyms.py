"""Ranking the detector's labels against the VLM's aliases."""

from __future__ import annotations

import numpy as np
import pytest

from stages.planning.synonyms import VocabularyRanker, vocabulary_of

# hand-made unit vectors: sofa ~ couch (0.9), ~ bench (0.6), far from tv
VECS = {"sofa": [1.0, 0.0, 0.0], "couch": [0.9, 0.436, 0.0], "bench": [0.6, 0.8, 0.0], "tv": [0.0, 0.0, 1.0],
        "settee": [0.95, 0.312, 0.0]}


def embed(texts: list[str]) -> np.ndarray:
    return np.array([VECS[t] for t in texts], np.float32)


def test_labels_nearest_the_aliases_best_first_above_the_floor() -> None:
    r = VocabularyRanker(["tv", "bench", "couch"], embed, floor=0.5, top=3)
    assert r(["sofa"]) == ["couch", "bench"]
    assert r(["sofa", "settee"]) == ["couch", "bench"]  # the best similarity to any alias counts
    assert VocabularyRanker(["tv", "bench", "couch"], embed, floor=0.7)(["Sofa "]) == ["couch"]
    assert VocabularyRanker(["tv", "bench", "couch"], embed, top=1)(["sofa"]) == ["couch"]
    assert r([]) == [] and r(["  "]) == []


def test_an_open_vocabulary_takes_the_aliases_themselves() -> None:
    assert VocabularyRanker(None)(["Sofa", "settee", "sofa"]) == ["sofa", "settee"]


def test_vocabularies_by_name() -> None:
    assert "couch" in vocabulary_of("coco") and "couch" in vocabulary_of("categories")
    assert vocabulary_of("open") is None
    with pytest.raises(ValueError, match="vocabulary must be one of"):
        vocabulary_of("lvis")
