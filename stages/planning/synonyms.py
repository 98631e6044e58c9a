"""Ranking the detector's labels against the VLM's aliases of a target (RTNav's synonyms step).

The VLM proposes up to two aliases; this ranks the detector's vocabulary by sentence-embedding
similarity to them (all-MiniLM-L6-v2, as the detector's own name matching) and keeps the best few
above a floor, for the VLM to confirm. An open-vocabulary detector (OWLv2) has no fixed vocabulary:
the aliases themselves are the labels to confirm.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from stages.detect.vocab import Embedder, default_embedder

VOCABULARIES = ("coco", "categories", "open")  # CenterNet's COCO labels, the semantic detector's, OWLv2


def vocabulary_of(name: str) -> tuple[str, ...] | None:
    """The label set a detector backend reports in, by the planner's param; None: open vocabulary."""
    if name == "coco":
        from stages.detect.centernet import COCO_LABELS

        return COCO_LABELS
    if name == "categories":
        from stages.common.categories import CATEGORIES

        return tuple(CATEGORIES)
    if name == "open":
        return None
    raise ValueError(f"vocabulary must be one of {', '.join(VOCABULARIES)}, not {name!r}")


class VocabularyRanker:
    """aliases -> up to `top` vocabulary labels, best first, each at least `floor` similar to one."""

    def __init__(self, vocabulary: Sequence[str] | None, embed: Callable[[list[str]], np.ndarray] | None = None,
                 floor: float = 0.5, top: int = 3) -> None:
        self.vocabulary = None if vocabulary is None else list(vocabulary)
        self.embed: Callable[[list[str]], np.ndarray] | Embedder | None = embed
        self.floor, self.top = floor, top

    def __call__(self, aliases: list[str]) -> list[str]:
        aliases = [a.strip().lower() for a in aliases if a.strip()]
        if not aliases:
            return []
        if self.vocabulary is None:
            return list(dict.fromkeys(aliases))[: self.top]
        embed = self.embed = self.embed or default_embedder()
        best = (embed(aliases) @ embed(self.vocabulary).T).max(axis=0)
        order = [int(i) for i in np.argsort(-best, kind="stable") if best[i] >= self.floor]
        return [self.vocabulary[i] for i in order[: self.top]]
