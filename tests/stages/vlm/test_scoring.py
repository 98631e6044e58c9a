"""p_yes from first-token distributions, choices from scores, alias lists: pure functions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stages.vlm.errors import VlmFailure
from stages.vlm.scoring import (
    choice_from_number_top,
    choice_from_scores,
    p_yes_from_top,
    parse_alias_list,
    top_from_logits,
    yes_no_mass,
)


def lp(p: float) -> float:
    return math.log(p)


def top(*pairs: tuple[str, float]) -> list[tuple[str, float]]:
    """(token, logprob) alternatives from (token, probability) pairs."""
    return [(t, lp(p)) for t, p in pairs]


# the rule, with the shipped defaults (no knob): (first-token alternatives, p_yes or None for malformed)
TABLE = [
    (top((" Yes", 0.8), (" No", 0.15)), 0.8 / 0.95),  # a clean answer: 0.842
    (top((" No", 0.6), (" Yes", 0.2)), 0.25),
    (top((" Yes", 0.375), (" yes", 0.225), (" No", 0.078), ("Answer", 0.2), ("no", 0.022), ("▁YES", 0.05),
         ("yesterday", 0.01)), 0.65 / 0.75),  # case and space variants summed, "yesterday" is not yes
    (top(("Sorry", 0.97), (" Yes", 0.02)), None),  # a refusal with a little yes and no "No": was 1.00
    (top(("Sorry", 0.45), (" Yes", 0.3), (" No", 0.25)), None),  # yes + no hold 0.55, but "Sorry" is on top
    (top((" Yes", 0.3), ("I", 0.29), ("It", 0.2), (" No", 0.1)), None),  # yes on top, yes + no 0.4: no majority
    (top((" Yes", 0.55), ("I", 0.4)), 1.0),  # yes on top and the majority, no absent: a confident yes
    (top((" Yes", 0.4)), None),  # the sampled token alone, at 0.4 (an empty list's old fallback): not a majority
    (top((" Yes", 0.4), ("So", 0.4), (" No", 0.15)), None),  # a tie at the top is not an answer
    ([], None),  # empty alternatives
    ([("Answer", lp(0.9)), ("The", lp(0.1))], None),
    ([(" Yes", lp(1e-5)), (" 7", lp(0.9))], None),
    ([(" Yes", float("-inf")), (" No", float("nan"))], None),  # no finite logprob: nothing to read
]


@pytest.mark.parametrize("alternatives, want", TABLE)
def test_the_yes_no_rule(alternatives, want) -> None:
    if want is None:
        with pytest.raises(VlmFailure) as e:
            p_yes_from_top(alternatives)
        assert e.value.kind == "malformed"
    else:
        assert p_yes_from_top(alternatives) == pytest.approx(want)


def test_a_clean_answer_reads_0_842() -> None:
    assert round(p_yes_from_top(top((" Yes", 0.8), (" No", 0.15))), 3) == 0.842


def test_case_and_space_variants_are_summed() -> None:
    yes, no = yes_no_mass(TABLE[2][0])
    assert yes == pytest.approx(0.65) and no == pytest.approx(0.1)


def test_completions_dict_and_chat_pairs_read_alike() -> None:
    from stages.vlm.scoring import top_pairs

    d = {" Yes": lp(0.6), " No": lp(0.2)}
    assert p_yes_from_top(top_pairs(d)) == p_yes_from_top(list(d.items())) == pytest.approx(0.75)


def logits_of(probs: dict[int, float], n: int = 1000) -> np.ndarray:
    """Logits over `n` tokens with the given probabilities, the rest spread evenly."""
    rest = (1 - sum(probs.values())) / (n - len(probs))
    p = np.full(n, rest)
    for i, v in probs.items():
        p[i] = v
    return np.log(p) + 3.0  # logits are probabilities up to a constant


TEXT = {1: " Yes", 2: "yes", 5: " No", 6: "no", 9: "Sorry"}.get


@pytest.mark.parametrize("probs, want", [
    ({1: 0.6, 2: 0.2, 5: 0.15}, 0.8 / 0.95),  # the variant ids summed
    ({9: 0.97, 1: 0.02}, None),  # a refusal, from the full distribution the same as from top_logprobs
    ({9: 0.4, 1: 0.35, 5: 0.2}, None),  # the most probable token is not an answer
    ({}, None),  # every token alike: yes and no carry 0.4% together
])
def test_the_local_backends_logits_go_through_the_same_rule(probs, want) -> None:
    alternatives = top_from_logits(logits_of(probs), [1, 2], [5, 6], lambda i: TEXT(i, f"<{i}>"))
    if want is None:
        with pytest.raises(VlmFailure) as e:
            p_yes_from_top(alternatives)
        assert e.value.kind == "malformed"
    else:  # the spread-out rest puts a little on the other variants (id 6 "no")
        assert p_yes_from_top(alternatives) == pytest.approx(want, abs=1e-3)


def test_choice_normalises_any_number_of_candidates() -> None:
    scores = [0.1] * 11 + [0.9, 0.2]  # 13 candidates: more than one digit token could name
    choice, probs = choice_from_scores(scores)
    assert choice == 11 and sum(probs) == pytest.approx(1.0) and len(probs) == 13
    with pytest.raises(VlmFailure):
        choice_from_scores([0.0, 0.0])
    with pytest.raises(VlmFailure):
        choice_from_scores([])


@pytest.mark.parametrize("text, want", [
    ("['sofa', 'settee']", ["sofa", "settee"]),
    ('Sure: ["Sofa", "couch", "sofa", "loveseat"]', ["sofa", "loveseat"]),  # the target and repeats dropped
    ("[]", []),
    ("```python\n['tv_monitor']\n```", ["tv monitor"]),
])
def test_alias_lists(text, want) -> None:
    assert parse_alias_list(text, "couch") == want


@pytest.mark.parametrize("text", ["sofa, settee", "['sofa', ", "[1, 2]", "[sofa]", ""])
def test_malformed_alias_lists(text) -> None:
    with pytest.raises(VlmFailure) as e:
        parse_alias_list(text, "couch")
    assert e.value.kind == "malformed"


def test_a_number_answers_a_choice_only_when_the_numbers_hold_the_majority_and_the_top() -> None:
    choice, probs = choice_from_number_top(top((" 2", 0.6), ("1", 0.2), ("3", 0.1), (" The", 0.05)), 3)
    assert choice == 1 and probs == pytest.approx([2 / 9, 6 / 9, 1 / 9])
    for bad in (top(("Sorry", 0.6), ("1", 0.3)),  # a refusal on top
                top(("1", 0.3), ("2", 0.15), ("I", 0.2), ("The", 0.2)),  # numbers on top, not the majority
                top(("4", 0.9), ("1", 0.05)),  # a number that names no candidate
                []):
        with pytest.raises(VlmFailure) as e:
            choice_from_number_top(bad, 3)
        assert e.value.kind == "malformed"
