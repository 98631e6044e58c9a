"""p_yes from first-token distributions, choices from scores, alias lists: pure functions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stages.vlm.errors import VlmFailure
from stages.vlm.scoring import choice_from_scores, p_yes_from_logits, p_yes_from_top, parse_alias_list, yes_no_mass


def lp(p: float) -> float:
    return math.log(p)


def test_case_and_space_variants_are_summed() -> None:
    top = [(" Yes", lp(0.375)), (" yes", lp(0.225)), (" No", lp(0.078)), ("Answer", lp(0.2)), ("no", lp(0.022)),
           ("▁YES", lp(0.05)), ("yesterday", lp(0.01))]
    yes, no = yes_no_mass(top)
    assert yes == pytest.approx(0.65) and no == pytest.approx(0.1)
    assert p_yes_from_top(top, min_mass=0.01) == pytest.approx(0.65 / 0.75)


def test_completions_dict_and_chat_pairs_read_alike() -> None:
    from stages.vlm.scoring import top_pairs

    d = {" Yes": lp(0.6), " No": lp(0.2)}
    assert p_yes_from_top(top_pairs(d), 0.01) == p_yes_from_top(list(d.items()), 0.01) == pytest.approx(0.75)


@pytest.mark.parametrize("top", [[], [("Answer", lp(0.9)), ("The", lp(0.1))], [(" Yes", lp(1e-5)), (" 7", lp(0.9))],
                                 [(" Yes", float("-inf")), (" No", float("nan"))]])
def test_neither_yes_nor_no_is_malformed_never_yes(top) -> None:
    with pytest.raises(VlmFailure) as e:
        p_yes_from_top(top, min_mass=0.01)
    assert e.value.kind == "malformed"


def test_p_yes_from_logits_sums_the_variant_ids() -> None:
    logits = np.full(10, -20.0)
    logits[[1, 2]] = math.log(3.0), math.log(1.0)  # yes variants
    logits[5] = math.log(1.0)  # no
    assert p_yes_from_logits(logits, [1, 2], [5, 6], 0.01) == pytest.approx(0.8)
    flat = np.zeros(1000)  # every token alike: yes and no carry 0.4% together
    with pytest.raises(VlmFailure):
        p_yes_from_logits(flat, [1, 2], [5, 6], 0.01)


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
