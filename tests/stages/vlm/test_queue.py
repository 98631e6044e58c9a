"""The queue rules and the service's clockwork on an explicit clock, with scripted backends."""

from __future__ import annotations

import threading

import pytest

from stages.vlm.backends.base import Backend, Job, Result
from stages.vlm.errors import VlmFailure
from stages.vlm.queue import RequestQueue
from stages.vlm.service import VlmService
from tests.stages.vlm.helpers import MS, request


def test_order_verify_then_synonyms_then_choose_oldest_first() -> None:
    q = RequestQueue()
    for p in [request(1, "choose", stamp_ms=0), request(2, "verify", stamp_ms=5), request(3, "synonyms", stamp_ms=1),
              request(4, "verify", stamp_ms=2)]:
        q.add(p)
    assert [q.pop_next().request.id for _ in range(4)] == [4, 2, 3, 1]
    assert q.pop_next() is None


def test_expiry_and_supersede_of_waiting_requests() -> None:
    q = RequestQueue()
    q.add(request(1, "choose", stamp_ms=0, deadline_ms=900))
    q.add(request(2, "choose", stamp_ms=10, deadline_ms=900))
    q.add(request(3, "verify", stamp_ms=0, deadline_ms=50))
    q.add(request(4, "choose", index=1, stamp_ms=20, deadline_ms=900))  # a new episode: the old one is over
    dropped = {p.request.id: why for p, why in q.drop(now_ns=60 * MS)}
    assert dropped == {1: "superseded", 2: "superseded", 3: "expired"}
    assert [p.request.id for p in q.waiting] == [4]


def test_a_newer_choose_of_another_episode_or_kind_does_not_supersede() -> None:
    q = RequestQueue()
    q.add(request(1, "choose", index=2, stamp_ms=0))
    q.add(request(2, "verify", index=2, stamp_ms=5))
    assert q.drop(now_ns=0) == []


class Scripted(Backend):
    """Answers what the test says, when the test says (a real thread, released by an event)."""

    name = "scripted"

    def __init__(self, inline: bool = False):
        self.inline = inline
        self.go = threading.Event()
        self.started: list[int] = []
        self.outcome: dict[int, Result | Exception] = {}

    def answer(self, job: Job) -> Result:
        self.started.append(job.request.id)
        if not self.inline:
            assert self.go.wait(10)
        out = self.outcome.get(job.request.id, Result(p_yes=0.9))
        if isinstance(out, Exception):
            raise out
        return out


def drain(svc: VlmService, now_ns: int, tries: int = 200) -> list:
    """Tick until the worker's answers are in (the worker is a real thread)."""
    out = []
    for _ in range(tries):
        svc.tick(now_ns)
        while (a := svc.pop_answer(now_ns)) is not None:
            out.append(a)
        if not svc.flights and not svc.queue:
            return out
        threading.Event().wait(0.005)
    return out


def test_in_flight_choose_is_superseded_at_once_and_its_late_result_dropped() -> None:
    be = Scripted()
    svc = VlmService(be)
    svc.tick(0, [request(1, "choose", stamp_ms=0, candidates=["a", "b"])])
    svc.tick(10 * MS, [request(2, "choose", stamp_ms=10, candidates=["c", "d"])])
    a = svc.pop_answer(10 * MS)
    assert (a.id, a.error, a.choice, a.probs) == (1, "superseded", None, [])
    assert svc.flights[0].pending.request.id == 2
    be.outcome[2] = Result(choice=1, probs=[0.3, 0.7])
    be.go.set()
    answers = drain(svc, 20 * MS)
    assert [(x.id, x.error, x.choice) for x in answers] == [(2, None, 1)]  # 1's result never shows up
    assert svc.stats.calls["choose"] == 2 and svc.stats.errors["superseded"] == 1
    svc.close()


def test_a_request_past_its_deadline_is_expired_even_in_flight() -> None:
    be = Scripted()
    svc = VlmService(be)
    svc.tick(0, [request(1, "verify", deadline_ms=100), request(2, "verify", deadline_ms=100, stamp_ms=1)])
    assert [f.pending.request.id for f in svc.flights] == [1]  # one at a time: 2 waits
    svc.tick(100 * MS)
    got = sorted((a.id, a.error) for a in [svc.pop_answer(100 * MS), svc.pop_answer(100 * MS)])
    assert got == [(1, "expired"), (2, "expired")]
    assert all(x is None for x in (svc.pop_answer(100 * MS),))
    be.go.set()
    assert drain(svc, 200 * MS) == []
    svc.close()


def test_failures_become_answers_with_the_fallback_and_are_counted() -> None:
    be = Scripted(inline=True)
    be.outcome = {1: VlmFailure("malformed", "neither yes nor no"), 2: VlmFailure("unavailable", "down"),
                  3: RuntimeError("bug"), 4: Result(p_yes=0.2)}
    svc = VlmService(be)
    svc.tick(0, [request(i, "verify", stamp_ms=i) for i in (1, 2, 3, 4)])
    answers = [svc.pop_answer(5 * MS) for _ in range(4)]
    assert answers[0].id == 4 and answers[0].p_yes == 0.2  # the real answer goes out first
    errs = {a.id: a.error for a in answers[1:]}
    assert errs == {1: "malformed", 2: "unavailable", 3: "backend"}
    assert all(a.p_yes is None and a.choice is None and a.synonyms == [] for a in answers[1:])
    assert dict(svc.stats.errors) == {"malformed": 1, "unavailable": 1, "backend": 1}


def test_an_answer_ready_in_time_but_published_too_late_goes_out_expired() -> None:
    svc = VlmService(Scripted(inline=True))
    svc.tick(0, [request(1, "verify", deadline_ms=30), request(2, "verify", deadline_ms=30, stamp_ms=1)])
    assert svc.pop_answer(10 * MS).error is None
    late = svc.pop_answer(40 * MS)  # one answer per step: the second step came after the deadline
    assert (late.id, late.error, late.p_yes) == (2, "expired", None)


def test_a_repeated_id_is_ignored() -> None:
    be = Scripted(inline=True)
    svc = VlmService(be)
    svc.tick(0, [request(1), request(1)])
    assert be.started == [1]


@pytest.mark.parametrize("kind", ["verify", "choose", "synonyms"])
def test_latency_is_from_the_request_stamp_to_the_publish(kind) -> None:
    svc = VlmService(Scripted(inline=True))
    svc.tick(30 * MS, [request(1, kind, stamp_ms=10, deadline_ms=500)])
    assert svc.pop_answer(45 * MS).latency_ms == pytest.approx(35.0)
