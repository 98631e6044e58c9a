"""The `look_scores` channel: the looker stage's per-object results, which the planner reads.

A slot holding every object looked at this episode, not only the newest look (at most
`MAX_OBJECTS`, the most recently looked at), so a reader that missed a message loses nothing: the
planner folds an object's result when its `views` count grows. 32 objects take under 5 KB.
"""

from __future__ import annotations

from pydantic import Field

from pipeline.ports import Port
from stages.common.messages import EpisodeTag, Meta


class LookScore(Meta):
    """One object's look so far."""

    id: int  # the object graph's id (MapObject.id)
    label: str = Field(max_length=40)  # the label looked for (the object's)
    score: float = Field(ge=0, le=1)  # across the views scored (LookConfig.aggregate)
    views: int = Field(ge=1)  # views scored (each a new best-view frame of the object)
    view_score: float = Field(ge=0, le=1)  # the newest view's
    frame_id: int  # the newest view's frame


MAX_OBJECTS = 32  # objects a message holds (the most recently looked at): a bounded meta


class LookScoresMeta(EpisodeTag):
    objects: list[LookScore] = Field(default=[], max_length=MAX_OBJECTS)


LOOK_SCORES = Port(meta=LookScoresMeta)
