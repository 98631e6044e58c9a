"""The synchronous loop's frame gate: a frame opens a loop only once the action answering the last
one taken is carried out; a new episode opens at once; a lost loop reopens after reopen_s."""

from __future__ import annotations

from stages.common import messages as m
from stages.detect.gate import AfterActionGate
from tests.stages.builders import CAMERA, LIMITS


def frame(step: int, cmd_step: int, acting: bool = False, index: int = 0) -> m.ObsMeta:
    return m.ObsMeta(index=index, episode=str(index), step=step, scene="s", category="tv", sim_time=step / 30,
                     done=False, cmd_step=cmd_step, collided=False, acting=acting, limits=LIMITS, camera=CAMERA)


def test_one_loop_at_a_time() -> None:
    g = AfterActionGate(reopen_s=30.0)
    assert g.take(frame(0, -1), 0.0)  # the episode's first frame
    assert not g.take(frame(3, -1), 0.1)  # the loop is thinking (real: the world renders on)
    assert not g.take(frame(6, 4, acting=True), 0.2)  # its action (answering state 4) is running
    assert g.take(frame(39, 4), 1.3)  # done: the next loop
    assert not g.take(frame(42, 4), 1.4)
    assert g.take(frame(1, 50, index=1), 1.5)  # a new episode opens at once
    assert g.reopened == 0


def test_a_lost_loop_reopens_and_is_counted() -> None:
    g = AfterActionGate(reopen_s=1.0)
    assert g.take(frame(0, -1), 0.0)
    assert not g.take(frame(3, -1), 0.5)
    assert g.take(frame(33, -1), 1.2) and g.reopened == 1
