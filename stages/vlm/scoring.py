"""Reading answers: p_yes from a first-token distribution, a choice from per-candidate scores, an
alias list from generated text. Pure functions; a distribution that does not answer the question
raises `VlmFailure("malformed")`, so a malformed answer is never read as yes.

The yes/no rule (`p_yes_from_top`, the one both model backends use): the first token answers only
when yes and no together hold more than half of its probability and the most probable token is a
yes or a no; then p_yes = P(yes) / (P(yes) + P(no)). Anything else (a refusal, "It", an empty list
of alternatives) is malformed.

The number rule (`choice_from_number_top`, a `choose` shown as numbered panels with the paper's
prompt): the same, with the numbers 1..n in place of yes and no: they must hold the majority and
the most probable token be one of them; `probs` are their probabilities normalised.
"""

from __future__ import annotations

import ast
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence

import numpy as np

from stages.vlm.errors import VlmFailure

YES_WORDS = ("yes",)
NO_WORDS = ("no",)
MAJORITY = 0.5  # yes + no must hold more than this of the first token's probability: fixed, not a knob


def answer_word(token: str) -> str:
    """A token's word for yes/no matching: leading/trailing space (and SentencePiece's '▁') and case
    dropped, so ' Yes', 'yes', 'YES', '▁yes' all read 'yes'."""
    return token.replace("▁", " ").strip().lower()


def yes_no_mass(top: Iterable[tuple[str, float]]) -> tuple[float, float]:
    """(P(yes), P(no)) summed over every variant of each word in `top` (token, logprob) pairs."""
    return _masses(_probabilities(top))


def _masses(pairs: list[tuple[str, float]]) -> tuple[float, float]:
    yes = no = 0.0
    for token, p in pairs:
        word = answer_word(token)
        if word in YES_WORDS:
            yes += p
        elif word in NO_WORDS:
            no += p
    return yes, no


def p_yes_from_top(top: Iterable[tuple[str, float]]) -> float:
    """P(yes) / (P(yes) + P(no)) from the first token's (token, logprob) alternatives, by the module's
    rule: malformed unless yes and no hold the majority and the most probable token is one of them."""
    pairs = _probabilities(top)
    if not pairs:
        raise VlmFailure("malformed", "no first-token alternatives to read yes or no from")
    yes, no = _masses(pairs)
    answers = [p for t, p in pairs if answer_word(t) in (*YES_WORDS, *NO_WORDS)]
    others = [(t, p) for t, p in pairs if answer_word(t) not in (*YES_WORDS, *NO_WORDS)]
    best, best_p = max(others, key=lambda tp: tp[1], default=("", 0.0))
    if not max(answers, default=0.0) > best_p:  # a tie is not an answer either
        raise VlmFailure("malformed", f"the first token is {best!r} (p {best_p:.3g}), neither yes nor no "
                                      f"(P(yes)={yes:.3g}, P(no)={no:.3g})")
    if not yes + no > MAJORITY:
        raise VlmFailure("malformed", f"yes and no hold {yes + no:.3g} of the first token's probability, not the "
                                      f"majority (P(yes)={yes:.3g}, P(no)={no:.3g})")
    return yes / (yes + no)


def choice_from_number_top(top: Iterable[tuple[str, float]], n: int) -> tuple[int, list[float]]:
    """(index of the chosen candidate, a probability per candidate) from the first token's alternatives,
    each candidate named by its number 1..n; malformed unless the numbers hold the majority and the
    most probable token is one of them."""
    pairs = _probabilities(top)
    if not pairs:
        raise VlmFailure("malformed", "no first-token alternatives to read a number from")
    words = [str(k) for k in range(1, n + 1)]
    mass = [sum(p for t, p in pairs if answer_word(t) == w) for w in words]
    others = [(t, p) for t, p in pairs if answer_word(t) not in words]
    best, best_p = max(others, key=lambda tp: tp[1], default=("", 0.0))
    top_number = max((p for t, p in pairs if answer_word(t) in words), default=0.0)
    if not top_number > best_p:
        raise VlmFailure("malformed", f"the first token is {best!r} (p {best_p:.3g}), not a number 1-{n}")
    if not sum(mass) > MAJORITY:
        raise VlmFailure("malformed", f"the numbers 1-{n} hold {sum(mass):.3g} of the first token's probability, "
                                      "not the majority")
    total = sum(mass)
    probs = [m / total for m in mass]
    return int(np.argmax(probs)), probs


def top_from_logits(logits: np.ndarray, yes_ids: Sequence[int], no_ids: Sequence[int],
                    text: Callable[[int], str]) -> list[tuple[str, float]]:
    """A full next-token logit vector as the (token, logprob) alternatives `p_yes_from_top` reads:
    every yes and no variant's id, and the most probable token (all the rule needs). `text` names an id."""
    z = np.asarray(logits, np.float64)
    logp = z - z.max()
    logp -= math.log(float(np.exp(logp).sum()))
    ids = list(dict.fromkeys([*yes_ids, *no_ids, int(np.argmax(logp))]))
    return [(text(i), float(logp[i])) for i in ids]


def _probabilities(top: Iterable[tuple[str, float]]) -> list[tuple[str, float]]:
    """(token, probability) of the pairs whose logprob is a finite number."""
    out = []
    for token, logprob in top:
        if logprob is None or not math.isfinite(logprob):
            continue
        out.append((str(token), math.exp(logprob)))
    return out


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
