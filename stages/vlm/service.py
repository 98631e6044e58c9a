"""The VLM service, runtime-free: requests in, answers out, on an explicit clock.

`tick(now_ns, new, truth)` takes the new requests, answers `expired` / `superseded` what the queue
rules say (waiting or in flight: an in-flight job is told to stop and its result is dropped),
collects finished jobs and starts new ones; `pop_answer(now_ns)` hands out one answer (the stage
publishes one message per step): real answers before error notices, each re-checked against its
deadline at that moment, so nothing is ever published after its deadline except as `expired`.
Backends run in a worker thread (`concurrency` at once) so a step never waits for a model; an
`inline` backend (the oracle stand-in) answers at once and its answer is held until `ready_ns`.

Under the lockstep clock (`latency` given: the stage's pipeline.latency.LatencyModel) the service is
virtual: every backend is called inline (its wall time does not matter), the answer is held until
start + L, L drawn per request (keyed by the request's episode and id, by its kind, with a cost per
`choose` candidate; `measured`: the call's wall time, or the stand-in's own emulated latency), and
at most `concurrency` requests are in flight in virtual time: no thread decides anything.
"""

from __future__ import annotations

import logging
import time
from collections import Counter, deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stages.common.messages import TruthMeta, VlmAnswerMeta, VlmError
from stages.vlm.backends.base import Backend, Job, Result
from stages.vlm.errors import Cancelled, VlmFailure
from stages.vlm.queue import Pending, RequestQueue, dropped_because

QUIET_KINDS = ("expired", "superseded")  # the queue working as meant: logged at info, not warning


@dataclass
class Flight:
    pending: Pending
    job: Job
    future: Future | None = None
    result: Result | None = None
    failure: BaseException | None = None
    ready_ns: int = 0  # lockstep: not collected before this virtual time

    def finished(self) -> bool:
        return self.future is None or self.future.done()


@dataclass
class Outgoing:
    pending: Pending
    result: Result | None
    error: VlmError | None
    why: str = ""


@dataclass
class Stats:
    """Counts of published answers, by request kind and by error, overall and per episode."""

    calls: Counter = field(default_factory=Counter)  # requests answered, by kind
    errors: Counter = field(default_factory=Counter)  # by error kind
    latency_ms: dict[str, list[float]] = field(default_factory=dict)  # served answers, by kind
    episodes: dict[int, dict] = field(default_factory=dict)

    def add(self, a: VlmAnswerMeta) -> None:
        ep = self.episodes.setdefault(a.index, {"calls": Counter(), "errors": Counter(), "latency_ms": []})
        self.calls[a.kind] += 1
        ep["calls"][a.kind] += 1
        if a.error:
            self.errors[a.error] += 1
            ep["errors"][a.error] += 1
        else:
            self.latency_ms.setdefault(a.kind, []).append(a.latency_ms)
            ep["latency_ms"].append(a.latency_ms)

    def fields(self) -> dict:
        lat = [v for vs in self.latency_ms.values() for v in vs]
        return {"vlm_calls": dict(self.calls), "vlm_errors": dict(self.errors),
                "vlm_latency_p50_ms": _pct(lat, 50), "vlm_latency_p95_ms": _pct(lat, 95),
                "vlm_latency_ms_by_kind": {k: {"p50": _pct(v, 50), "p95": _pct(v, 95), "n": len(v)}
                                           for k, v in self.latency_ms.items()},
                "vlm_episodes": {str(i): self.episode(i) for i in self.episodes}}

    def episode(self, index: int) -> dict:
        """One episode's figures: requests answered and errors, by kind; the served answers' latency
        p50/p95 (None without any). Zeros for an episode with no answer yet."""
        e = self.episodes.get(index) or {"calls": {}, "errors": {}, "latency_ms": []}
        return {"vlm_calls": dict(e["calls"]), "vlm_errors": dict(e["errors"]),
                "vlm_latency_p50_ms": _pct(e["latency_ms"], 50), "vlm_latency_p95_ms": _pct(e["latency_ms"], 95)}


def _pct(v: list[float], q: float) -> float | None:
    return round(float(np.percentile(v, q)), 1) if v else None


class VlmService:
    def __init__(self, backend: Backend, log: logging.Logger | None = None, latency: Any = None,
                 episode_key: Any = None):
        self.backend = backend
        self.latency = latency  # lockstep: the model of each request's latency (None: threads, the wall clock)
        self.episode_key = episode_key or (lambda index: index)  # an episode index -> its key for draws
        self.log = log or logging.getLogger("rtnav.vlm")
        self.queue = RequestQueue()
        self.flights: list[Flight] = []
        self.answers: deque[Outgoing] = deque()
        self.notices: deque[Outgoing] = deque()
        self.stats = Stats()
        self.truth: TruthMeta | None = None
        self._logged: Counter = Counter()
        self._pool = (None if backend.inline or latency is not None
                      else ThreadPoolExecutor(max(1, backend.concurrency), "vlm"))

    # ---- the clockwork ---------------------------------------------------------------------------
    def tick(self, now_ns: int, new: list[Pending] = (), truth: TruthMeta | None = None) -> None:
        if truth is not None:
            self.truth = truth
        known = {(p.request.index, p.request.id) for p in self._pendings()}
        for p in new:
            key = (p.request.index, p.request.id)
            if key in known:
                self._log("duplicate", f"request {p.request.id} of episode {p.request.index} is already queued: "
                                       "the repeat is ignored")
                continue
            known.add(key)
            self.queue.add(p)
        in_flight = [f.pending for f in self.flights]
        for p, why in self.queue.drop(now_ns, newer=in_flight):
            self.notices.append(Outgoing(p, None, why))
        everyone = self._pendings()
        for f in list(self.flights):
            why = dropped_because(f.pending, now_ns, self.queue.newest_episode, everyone)
            if why:
                f.job.cancelled.set()
                self.flights.remove(f)
                self.notices.append(Outgoing(f.pending, None, why))
            elif f.finished():
                self._collect(f, now_ns)
        self._start(now_ns)

    def _collect(self, f: Flight, now_ns: int) -> None:
        if f.future is not None:
            try:
                f.result = f.future.result()
            except BaseException as exc:
                f.failure = exc
        if f.ready_ns > now_ns or (f.result is not None and f.result.ready_ns > now_ns):
            return  # held: the emulated (lockstep: the drawn) latency has not passed yet
        self.flights.remove(f)
        if f.result is not None:
            self.answers.append(Outgoing(f.pending, f.result, None))
        elif isinstance(f.failure, Cancelled):
            return  # already answered (expired or superseded)
        elif isinstance(f.failure, VlmFailure):
            self.notices.append(Outgoing(f.pending, None, f.failure.kind, str(f.failure)))
        else:
            self.log.exception("%s backend failed on request %s", self.backend.name, f.pending.request.id,
                               exc_info=f.failure)
            self.notices.append(Outgoing(f.pending, None, "backend", f"{type(f.failure).__name__}: {f.failure}"))

    def _start(self, now_ns: int) -> None:
        virtual = self.latency is not None
        limit = max(1, self.backend.concurrency)
        while self.queue and ((self.backend.inline and not virtual) or len(self.flights) < limit):
            p = self.queue.pop_next()
            job = Job(p.request, p.stamp_ns, self.truth, image=p.image,
                      now_ns=(lambda t=now_ns: t) if virtual else time.monotonic_ns)
            f = Flight(p, job)
            if virtual:
                self._answer_virtual(f, now_ns)
            elif self.backend.inline:
                try:
                    f.result = self.backend.answer(job)
                except BaseException as exc:
                    f.failure = exc
            else:
                f.future = self._pool.submit(self.backend.answer, job)
            self.flights.append(f)
            if f.finished():
                self._collect(f, now_ns)

    def _answer_virtual(self, f: Flight, now_ns: int) -> None:
        """Lockstep: the answer computed now, held until now + L (the request's drawn latency)."""
        r = f.pending.request
        w0 = time.monotonic_ns()
        try:
            f.result = self.backend.answer(f.job)
        except BaseException as exc:
            f.failure = exc
        wall = time.monotonic_ns() - w0
        own = f.result.ready_ns - now_ns if f.result is not None and f.result.ready_ns else wall
        lat = self.latency.draw_ns(max(0, own), self.episode_key(r.index), r.id, kind=r.kind,
                                   candidates=len(r.candidates) if r.kind == "choose" else 0)
        f.ready_ns = now_ns + lat  # a failure too is known only when its latency has passed
        if f.result is not None:
            f.result.ready_ns = 0

    def _pendings(self) -> list[Pending]:
        return [*self.queue.waiting, *(f.pending for f in self.flights)]

    # ---- answers out -----------------------------------------------------------------------------
    def pop_answer(self, now_ns: int) -> VlmAnswerMeta | None:
        """The next answer to publish (real answers first), its latency measured now."""
        out = self.answers.popleft() if self.answers else self.notices.popleft() if self.notices else None
        if out is None:
            return None
        r = out.pending.request
        if out.error is None and now_ns >= r.deadline_ns:  # ready in time, but the step came too late
            out = Outgoing(out.pending, None, "expired")
        a = to_answer(out, self.backend.name, (now_ns - out.pending.stamp_ns) / 1e6)
        self.stats.add(a)
        if a.error:
            self._log(a.error, f"{r.kind} request {r.id} (episode {r.index}): {a.error}" + (f": {out.why}"
                                                                                            if out.why else ""))
        return a

    def pending_answers(self) -> int:
        return len(self.answers) + len(self.notices)

    def busy(self) -> bool:
        return bool(self.queue or self.flights or self.answers or self.notices)

    def _log(self, kind: str, msg: str) -> None:
        """Each kind logged the first 3 times, then every 50th (counted in the results either way)."""
        self._logged[kind] += 1
        n = self._logged[kind]
        if n <= 3 or n % 50 == 0:
            level = logging.INFO if kind in QUIET_KINDS else logging.WARNING
            self.log.log(level, "vlm %s (%s #%d): %s", self.backend.name, kind, n, msg)

    def close(self) -> None:
        for f in self.flights:
            f.job.cancelled.set()
        if self._pool is not None:
            # an in-process model must finish its current eval before it is freed (one call, ~0.2 s);
            # a remote call is left to end on its own (its timeout, at most the deadline): teardown is quick
            self._pool.shutdown(wait=self.backend.in_process, cancel_futures=True)
        self.backend.close()


def to_answer(out: Outgoing, backend: str, latency_ms: float) -> VlmAnswerMeta:
    """The answer message; an error carries the defined fallback (no p_yes, no choice, no synonyms)."""
    r = out.pending.request
    base = {"id": r.id, "kind": r.kind, "index": r.index, "latency_ms": max(0.0, latency_ms), "backend": backend}
    if out.error is not None or out.result is None:
        return VlmAnswerMeta(**base, error=out.error or "backend")
    res = out.result
    return VlmAnswerMeta(**base, p_yes=res.p_yes, choice=res.choice, probs=res.probs, synonyms=res.synonyms)
