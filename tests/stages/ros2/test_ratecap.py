"""The bridge's state cap keeps a source's full rate on the step's timer grid, and caps a faster one."""

from __future__ import annotations

from stages.ros2.ratecap import RateCap


def states_in(seconds: float, source_hz: float, step_hz: float = 100.0, cap_hz: float = 30.0,
              fixed_rate: bool = False, bunched_every: int = 0) -> int:
    """States out of a step polled at step_hz that sends each new source sample when the cap allows
    (as the robot bridge does), and with `fixed_rate` the newest sample again after 1.4 periods with
    none. `bunched_every`: every k-th sample arrives late, together with the next one. `source_hz`
    slightly under the cap drifts through every phase against the cap's schedule."""
    cap, sent, last_sample, sent_at = RateCap(cap_hz), 0, -1, -1.0
    for k in range(int(seconds * step_hz)):
        now = k / step_hz
        sample = int(now * source_hz)  # the newest sample's index at this step
        if bunched_every and sample % bunched_every == 0:
            sample -= 1  # this one is late: it comes in with the next, which supersedes it
        fresh = sample != last_sample
        if fresh and cap.ready(now):
            cap.take(now)
        elif not (fixed_rate and not fresh and now - sent_at >= 1.4 * cap.period):
            continue
        sent, last_sample, sent_at = sent + 1, sample, now
    return sent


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
    assert states_in(10.0, 30.0, bunched_every=5, fixed_rate=True) >= 295


def test_the_fixed_rate_fills_a_slower_source_up_to_the_rate_and_never_past_it() -> None:
    assert states_in(10.0, 15.0) <= 151
    assert 295 <= states_in(10.0, 15.0, fixed_rate=True) <= 302
    assert states_in(10.0, 100.0, fixed_rate=True) <= 302


def test_a_source_a_little_slower_than_the_cap_keeps_every_sample_with_the_fixed_rate() -> None:
    # 29.98 Hz against 30: the sample's phase drifts across the cap's slots; no repeat may take a
    # slot that a new sample then waits for (and loses to the next)
    assert states_in(60.0, 29.98, fixed_rate=True) == states_in(60.0, 29.98) == int(60 * 29.98) + 1
