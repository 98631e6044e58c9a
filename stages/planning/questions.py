"""The words of the planner's verify question about a candidate (pure): what the policy asks and
what the verifiers' calibration asks, so that both ask the same."""

from __future__ import annotations

from collections.abc import Collection, Sequence


def verify_question(label: str, score: float, n_views: int, distance_m: float, nearby: Sequence[str],
                    other_labels: Sequence[str], targets: Collection[str]) -> tuple[str, list[str]]:
    """The candidate's description and the labels it competes with (its other votes and the labels of
    the objects near it, the target's own labels and its label left out)."""
    desc = (f"a {label} (detector score {score:.2f}, seen in {n_views} views) {distance_m:.1f} m away"
            + (f"; near it: {', '.join(nearby)}" if nearby else ""))
    competing = [lb for lb in dict.fromkeys([*other_labels, *nearby]) if lb not in targets and lb != label]
    return desc, competing
