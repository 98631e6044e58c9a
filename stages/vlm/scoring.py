"""Reading answers: p_yes from a first-token distribution, a choice from per-candidate scores, an
alias list from generated text. Pure functions; a distribution that does not answer the question
raises `VlmFailure("malformed")`, so a malformed answer is never read as yes."""

from __future__ import annotations

import ast
import math
import re
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from stages.vlm.errors import VlmFailure

YES_WORDS = ("yes",)
NO_WORDS = ("no",)


def answer_word(token: str) -> str:
    """A token's word for yes/no matching: leading/trailing space (and SentencePiece's '▁') and case
    dropped, so ' Yes', 'yes', 'YES', '▁yes' all read 'yes'."""
    return token.replace("▁", " ").strip().lower()


def yes_no_mass(top: Iterable[tuple[str, float]]) -> tuple[float, float]:
    """(P(yes), P(no)) summed over every variant of each word in `top` (token, logprob) pairs."""
    yes = no = 0.0
    for token, logprob in top:
        if logprob is None or not math.isfinite(logprob):
            continue
        word = answer_word(str(token))
        if word in YES_WORDS:
            yes += math.exp(logprob)
        elif word in NO_WORDS:
            no += math.exp(logprob)
    return yes, no


def p_yes_from_top(top: Iterable[tuple[str, float]], min_mass: float) -> float:
    """P(yes) / (P(yes) + P(no)) from first-token (token, logprob) pairs; malformed if the two words
    together carry less than `min_mass` of the probability (the model answered something else)."""
    yes, no = yes_no_mass(top)
    return _ratio(yes, no, min_mass)


def p_yes_from_logits(logits: np.ndarray, yes_ids: Sequence[int], no_ids: Sequence[int], min_mass: float) -> float:
    """The same from a full next-token logit vector and the token ids of each word's variants."""
    z = np.asarray(logits, np.float64)
    z = z - z.max()
    p = np.exp(z)
    p /= p.sum()
    return _ratio(float(p[list(yes_ids)].sum()), float(p[list(no_ids)].sum()), min_mass)


def _ratio(yes: float, no: float, min_mass: float) -> float:
    if not yes + no > 0.0 or yes + no < min_mass:
        raise VlmFailure("malformed", f"first token is neither yes nor no (P(yes)={yes:.3g}, P(no)={no:.3g})")
    return yes / (yes + no)


def choice_from_scores(scores: Sequence[float]) -> tuple[int, list[float]]:
    """(argmax, scores normalised to sum 1) from one non-negative score per candidate (each
    candidate's p_yes); ties go to the first. All zero: malformed."""
    s = np.asarray(scores, np.float64)
    if s.size == 0:
        raise VlmFailure("malformed", "no candidates to choose from")
    if not np.all(np.isfinite(s)) or np.any(s < 0) or s.sum() <= 0:
        raise VlmFailure("malformed", f"candidate scores {list(s)} do not make a distribution")
    return int(np.argmax(s)), [float(v) for v in s / s.sum()]


_LIST = re.compile(r"\[[^\[\]]*\]")


def parse_alias_list(text: str, target: str, limit: int = 2) -> list[str]:
    """Aliases from a reply that should hold a Python list of strings (`['sofa', 'settee']`):
    lowercased, underscores as spaces, the target itself and repeats dropped, at most `limit`. A reply
    with no parsable list is malformed; an empty list is a valid answer (no aliases)."""
    match = _LIST.search(text or "")
    if match is None:
        raise VlmFailure("malformed", f"no list in the reply {text[:60]!r}")
    try:
        items = ast.literal_eval(match.group(0))
    except (SyntaxError, ValueError):
        raise VlmFailure("malformed", f"the list in the reply does not parse: {match.group(0)[:60]!r}") from None
    if not isinstance(items, list) or not all(isinstance(i, str) for i in items):
        raise VlmFailure("malformed", f"the reply's list is not a list of names: {match.group(0)[:60]!r}")
    own = normalise_label(target)
    out: list[str] = []
    for item in items:
        name = normalise_label(item)
        if name and name != own and name not in out:
            out.append(name)
    return out[:limit]


def normalise_label(label: str) -> str:
    return " ".join(str(label).replace("_", " ").lower().split())


def top_pairs(top: Mapping[str, float] | Iterable[tuple[str, float]]) -> list[tuple[str, float]]:
    """(token, logprob) pairs from a dict (completions API) or pairs (chat API)."""
    return list(top.items()) if isinstance(top, Mapping) else list(top)
