"""The looker stage's step on plain messages: each candidate's new best view is looked at once, one
look a step, and every object looked at this episode is published; a new episode starts afresh."""

from __future__ import annotations

import numpy as np

from stages.verify.stage import LookerStage
from tests.stages.builders import candidate, noise_frame, objects_with_views


class FakeLooker:
    """Scores a view by its box's left edge (x1 / 1000) and remembers what it was shown."""

    def __init__(self) -> None:
        self.calls: list[tuple[int, tuple[float, ...], str]] = []

    def score_view(self, rgb: np.ndarray, box: tuple[float, ...], label: str) -> float:
        self.calls.append((int(rgb[0, 0, 0]), tuple(box), label))
        return box[0] / 1000


class Looker(LookerStage):
    def build_looker(self, ctx):
        return FakeLooker()


def stage(**params) -> Looker:
    return Looker.for_test({"nice": 0, **params}, dims={"V": 2, "H": 240, "W": 320})


def views() -> np.ndarray:
    v = np.stack([noise_frame(seed=1), noise_frame(seed=2)])
    v[0, 0, 0, 0], v[1, 0, 0, 0] = 11, 22  # which row was looked at
    return v


def test_each_new_best_view_is_looked_at_once_one_a_step() -> None:
    st = stage()
    st.looker.calls.clear()  # the warm-up look at setup
    a = candidate(1, box=(100.0, 80.0, 180.0, 150.0), frame_id=5, row=0)
    b = candidate(2, box=(300.0, 80.0, 310.0, 150.0), frame_id=6, row=1)
    out = st.step({"objects": objects_with_views([a, b], views())})
    first = out["look_scores"].meta
    assert [(o.id, o.score, o.views, o.frame_id) for o in first.objects] == [(1, 0.1, 1, 5)]
    out = st.step({"objects": objects_with_views([a, b], views())})
    assert [(o.id, o.views) for o in out["look_scores"].meta.objects] == [(1, 1), (2, 1)]
    assert st.looker.calls == [(11, a.best_view.box, "couch"), (22, b.best_view.box, "couch")]
    assert st.step({"objects": objects_with_views([a, b], views())}) is None  # nothing new: nothing looked at
    # a new best view of object 1 (a later frame): looked at, its score the best of its two views
    a2 = candidate(1, box=(50.0, 80.0, 180.0, 150.0), frame_id=9, row=0)
    o1 = next(o for o in st.step({"objects": objects_with_views([a2, b], views())})["look_scores"].meta.objects
              if o.id == 1)
    assert (o1.views, o1.view_score, o1.score, o1.frame_id) == (2, 0.05, 0.1, 9)
    # relabelled by the object graph (a chair now, and the target's): looked at afresh as a chair
    chair = a2.model_copy(update={"label": "chair"})
    msg = objects_with_views([chair, b], views(), target_labels=("couch", "chair"))
    o1 = next(o for o in st.step({"objects": msg})["look_scores"].meta.objects if o.id == 1)
    assert (o1.label, o1.views) == ("chair", 1) and st.looker.calls[-1][2] == "chair"


def test_only_carried_candidates_of_the_target_are_looked_at_and_a_new_episode_starts_afresh() -> None:
    st = stage()
    st.looker.calls.clear()
    chair = candidate(3, label="chair", row=0)
    uncarried = candidate(4, row=-1)
    black = candidate(5, row=1).model_copy(update={"blacklisted": True})
    assert st.step({"objects": objects_with_views([chair, uncarried, black], views())}) is None
    assert st.looker.calls == []
    a = candidate(1, frame_id=5, row=0)
    st.step({"objects": objects_with_views([a], views())})
    nxt = objects_with_views([a], views())
    nxt.meta = nxt.meta.model_copy(update={"index": 1})
    out = st.step({"objects": nxt})  # the same object id and frame in a new episode: looked at again
    assert out["look_scores"].meta.index == 1 and [o.views for o in out["look_scores"].meta.objects] == [1]
    st.teardown()
    assert [r for r in st.ctx.rows if r[0] == "episodes"]


def test_at_most_one_look_per_interval() -> None:
    st = stage(min_interval_s=1000.0)
    a, b = candidate(1, frame_id=5, row=0), candidate(2, frame_id=6, row=1)
    assert st.step({"objects": objects_with_views([a, b], views())}) is not None
    assert st.step({"objects": objects_with_views([a, b], views())}) is None  # b waits for the interval


def test_always_keeps_the_looker_busy_for_measurements() -> None:
    st = stage(always=True)
    st.looker.calls.clear()
    a = candidate(1, frame_id=5, row=0)
    assert st.step({"objects": objects_with_views([a], views())}) is not None
    for _ in range(2):  # nothing new, looked at again all the same, nothing published
        assert st.step({"objects": objects_with_views([a], views())}) is None
    assert len(st.looker.calls) == 3
    assert st.step({"objects": objects_with_views([], views())}) is None  # no candidate: the middle of row 0
    assert st.looker.calls[-1] == (11, (80.0, 60.0, 240.0, 180.0), "chair")
