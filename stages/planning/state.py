"""The planner's episode state, typed: the phase with its own state, the verdict on each object,
why a frontier failed, and the one progress watchdog.

A phase's state is created when the phase is entered (`RtnavPolicy._enter`), so nothing carries
over from an earlier phase by accident: a second approach starts with a fresh stall timer and a
fresh progress watchdog. What must outlive a phase (the accepted target, the bans, the verdicts)
is the episode's, in `RtnavPolicy`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from stages.common import messages as m
from stages.planning.oscillation import OscillationWatchdog

Point = tuple[float, float]


def dist(a: Point, b: Point) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


class Phase(StrEnum):
    SPIN = "spin"  # turn in place once around
    EXPLORE = "explore"  # follow a frontier
    APPROACH = "approach"  # drive to the accepted target
    STOPPED = "stopped"  # the episode's end was decided


class ProgressWatchdog:
    """Has the robot moved `progress_m` within the last `progress_s`? Moving re-anchors it;
    `stalled` says when it has not, until the caller acts and calls `restart`."""

    def __init__(self, now_s: float, pos: Point, progress_m: float, progress_s: float) -> None:
        self.progress_m, self.progress_s = progress_m, progress_s
        self.restart(now_s, pos)

    def restart(self, now_s: float, pos: Point) -> None:
        self.anchor_s, self.anchor = now_s, pos

    def stalled(self, now_s: float, pos: Point) -> bool:
        if dist(pos, self.anchor) >= self.progress_m:
            self.restart(now_s, pos)
            return False
        return now_s - self.anchor_s >= self.progress_s


@dataclass
class Spinning:
    last_yaw: float
    turned: float = 0.0
    # set when the spin was started because no frontier was left (the time they ran out): if the
    # look around finds none either, exploring ends at once rather than after another wait
    no_frontier_since: float | None = None
    phase: Phase = field(default=Phase.SPIN, init=False)


@dataclass
class Exploring:
    progress: ProgressWatchdog
    oscillation: OscillationWatchdog  # made with the policy's OscillationConfig
    frontier: Point | None = None
    no_frontier_since: float | None = None
    phase: Phase = field(default=Phase.EXPLORE, init=False)


@dataclass
class Approaching:
    progress: ProgressWatchdog
    # within the stall radius: since when the robot has come no nearer the goal than `near_best_m`,
    # nor shortened its path below `near_best_path_m` (less `stall_progress_m`); progress restarts it
    near_since: float | None = None
    near_best_m: float = float("inf")
    near_best_path_m: float = float("inf")
    phase: Phase = field(default=Phase.APPROACH, init=False)


@dataclass
class Stopped:
    reason: str  # the end reason: found, explored
    phase: Phase = field(default=Phase.STOPPED, init=False)


PhaseState = Spinning | Exploring | Approaching | Stopped


@dataclass
class Target:
    """The accepted target; provisional when accepted from afar (verified again up close)."""

    obj: m.MapObject
    provisional: bool
    label: str = ""  # its label when accepted (the object graph's votes may relabel it later)


@dataclass
class GiveUp:
    """What a target given up had, so that one more approach can restore it."""

    rejections: int
    provisional: bool


@dataclass
class Verdict:
    """Everything the planner has concluded about one object of the map."""

    rejections: int = 0  # confident rejections (p_yes <= reject_p_yes); blacklist_after of them bar it
    accepted_at_m: float | None = None  # accepted, from this distance
    asked_views: int = 0  # the object's view count when last asked (0: ask on the next chance)
    asked_m: float = math.inf  # the robot's distance when last asked
    retry_at: float = -math.inf  # after an unanswered verification: not before this time (inf: given up)
    failures: int = 0  # error answers (no p_yes); verify_failures_max of them leave it undecided
    given_up: GiveUp | None = None  # the approach got nowhere (no path, no progress)
    retried: bool = False  # it had its one more approach


class FrontierFailure(StrEnum):
    UNREACHABLE = "unreachable"  # navigation found no path
    NO_PROGRESS = "no progress"  # the robot did not get anywhere towards it
    OSCILLATION = "oscillation"  # the robot turned left and right on the spot

    @property
    def bans_at_once(self) -> bool:
        """A robot that got stuck on the way is banned from it at once; no path may be a map
        artefact that the next frame clears, so it takes `ban_after` failures."""
        return self is not FrontierFailure.UNREACHABLE
