"""The synchronous agent's frame gate: one observe-think-act loop at a time.

A synchronous agent observes, thinks, then acts, and observes again only once its action is done.
In `sync` the world publishes one frame per action, so every frame opens a loop; in `real` it
renders at its own rate while the loop thinks and while the action runs, and those frames must not
open loops of their own. `AfterActionGate` takes a frame only when the robot has carried out the
command answering the last frame taken: the frame's state says the sim applied a command computed
from that frame's step or later (`cmd_step`) and finished it (`acting`). A new episode opens at once.
If no command comes back within `reopen_s` (a loop was lost), the gate reopens and counts it.
"""

from __future__ import annotations

from stages.common import messages as m


class AfterActionGate:
    def __init__(self, reopen_s: float | None = 60.0) -> None:
        self.reopen_s = reopen_s
        self.reopened = 0  # loops given up on (no command back within reopen_s)
        self.reset()

    def reset(self) -> None:
        self.index: int | None = None
        self.taken_step = -1  # the step of the last frame taken
        self.taken_at = 0.0

    def take(self, frame: m.ObsMeta, now_s: float) -> bool:
        """Whether `frame` opens the next loop (and if so, remember it)."""
        answered = frame.cmd_step >= self.taken_step and not frame.acting
        if frame.index != self.index or answered:
            self._open(frame, now_s)
            return True
        if self.reopen_s is not None and now_s - self.taken_at >= self.reopen_s and not frame.acting:
            self.reopened += 1
            self._open(frame, now_s)
            return True
        return False

    def _open(self, frame: m.ObsMeta, now_s: float) -> None:
        self.index, self.taken_step, self.taken_at = frame.index, frame.step, now_s
