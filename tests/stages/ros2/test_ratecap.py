"""The bridge's state cap keeps a source's full rate on the step's timer grid, and caps a faster one."""

from __future__ import annotations

from stages.ros2.ratecap import RateCap


def simulate(seconds: float, source_hz: float, step_hz: float = 100.0, cap_hz: float = 30.0,
             fixed_rate: bool = False, bunched_every: int = 0) -> tuple[int, float]:
    """(states, the oldest pose a state carried, s) out of a step polled at step_hz that sends each
    new source sample when its slot has come (as the robot bridge does), and with `fixed_rate` the
    newest sample again where a slot passes by half a period with none. `bunched_every`: every k-th
    sample arrives late, together with the next one. A source slightly slower than the cap drifts
    through every phase against the cap's slots."""
    cap, sent, last_sample, oldest = RateCap(cap_hz), 0, -1, 0.0
    for k in range(int(seconds * step_hz)):
        now = k / step_hz
        sample = int(now * source_hz)  # the newest sample's index at this step
        if bunched_every and sample % bunched_every == 0:
            sample -= 1  # this one is late: it comes in with the next, which supersedes it
        fresh = sample != last_sample
        if fresh and not cap.ready(now):
            continue
        if fresh or (fixed_rate and cap.overdue(now, 0.5 * cap.period)):
            cap.take(now)
            sent, last_sample, oldest = sent + 1, sample, max(oldest, now - sample / source_hz)
    return sent, oldest


def states_in(seconds: float, source_hz: float, **kw: float) -> int:
    return simulate(seconds, source_hz, **kw)[0]


def test_a_30_hz_source_on_a_100_hz_step_keeps_its_rate() -> None:
    assert states_in(10.0, 30.0) >= 295  # a gap rule passes every 40 ms here: 250


def test_a_faster_source_is_capped_at_the_rate() -> None:
    assert 295 <= states_in(10.0, 100.0) <= 302


def test_after_a_pause_at_most_one_period_of_credit() -> None:
    cap = RateCap(10.0)
    for _ in range(2):  # a start is a pause: one event now, one more on its credit
        assert cap.ready(0.0)
        cap.take(0.0)
    assert not cap.ready(0.05) and cap.ready(0.1)
    cap.take(5.0)  # a pause of 5 s earns one period of credit, not 50
    assert cap.ready(5.0)
    cap.take(5.0)
    assert not cap.ready(5.05) and cap.ready(5.1)


def test_bunched_samples_lose_states_one_per_sample_and_the_fixed_rate_keeps_the_rate() -> None:
    assert states_in(10.0, 30.0, bunched_every=5) <= 241  # every 5th sample lost to its bunch
    assert 295 <= states_in(10.0, 30.0, bunched_every=5, fixed_rate=True) <= 301


def test_the_fixed_rate_fills_a_slower_source_up_to_the_rate_and_never_past_it() -> None:
    assert states_in(10.0, 15.0) <= 151
    assert 295 <= states_in(10.0, 15.0, fixed_rate=True) <= 301
    assert states_in(10.0, 100.0, fixed_rate=True) <= 301


def test_a_source_drifting_across_the_slots_keeps_the_rate_and_fresh_poses() -> None:
    # 29.98 Hz against 30: its phase against the slots takes every value in 50 s
    states, oldest = simulate(60.0, 29.98, fixed_rate=True)
    assert 1795 <= states <= 1801
    assert oldest < 2 / 30  # no state carries a pose older than two periods


def test_overdue_only_after_a_first_event_and_by_the_slack() -> None:
    cap = RateCap(10.0)
    assert not cap.overdue(100.0, 0.05)  # nothing yet: no slot to be late for
    cap.take(0.0)
    cap.take(0.0)  # the start's credit: the next slot at 0.1
    assert not cap.overdue(0.14, 0.05) and cap.overdue(0.16, 0.05)
