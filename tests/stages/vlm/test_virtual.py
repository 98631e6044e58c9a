"""The VLM service under the lockstep clock: answers held for their drawn latency, concurrency simulated."""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.latency import LatencyModel, LatencySpec
from stages.vlm.backends.base import Backend, Job, Result
from stages.vlm.errors import VlmFailure
from stages.vlm.service import VlmService
from stages.vlm.stage import VlmStage
from tests.stages.vlm.helpers import MS, request


class Instant(Backend):
    """Answers at once (no thread); records the virtual time each job saw."""

    name = "instant"
    concurrency = 1

    def __init__(self) -> None:
        self.seen: list[tuple[int, float]] = []

    def answer(self, job: Job) -> Result:
        self.seen.append((job.request.id, job.seconds_left()))
        if job.request.id == 99:
            raise VlmFailure("refused", "no")
        return Result(p_yes=0.9)


def published(svc: VlmService, until_ms: int, step_ms: int = 50) -> list[tuple[int, int, str | None]]:
    """(publish time in ms, request id, error) of every answer, ticking every step_ms of virtual time."""
    out = []
    for t in range(0, until_ms + 1, step_ms):
        svc.tick(t * MS)
        while (a := svc.pop_answer(t * MS)) is not None:
            out.append((t, a.id, a.error))
    return out


def test_one_in_flight_at_a_time_each_held_for_its_latency() -> None:
    backend = Instant()
    svc = VlmService(backend, latency=LatencyModel(LatencySpec(fixed_ms=300), "vlm", 0))
    svc.tick(0, [request(1, deadline_ms=5000), request(2, deadline_ms=5000)])
    got = published(svc, 1000)
    # the second starts when the first is collected (the 300 ms tick), answered 300 ms later
    assert got == [(300, 1, None), (600, 2, None)]
    assert [round(s, 3) for _, s in backend.seen] == [5.0, 4.7]  # seconds left on the virtual clock
    assert svc._pool is None  # no thread


def test_kinds_and_candidates_set_the_latency_and_a_failure_waits_its_latency_too() -> None:
    spec = LatencySpec.model_validate({"fixed_ms": 500,
                                       "kinds": {"choose": {"fixed_ms": 100, "per_candidate_ms": 100}}})
    svc = VlmService(Instant(), latency=LatencyModel(spec, "vlm", 0))
    svc.tick(0, [request(1, kind="choose", candidates=["a", "b", "c"], deadline_ms=5000)])
    assert published(svc, 1000) == [(400, 1, None)]
    svc = VlmService(Instant(), latency=LatencyModel(spec, "vlm", 0))
    svc.tick(0, [request(99, deadline_ms=5000)])
    assert published(svc, 1000) == [(500, 99, "refused")]


def test_an_answer_past_its_deadline_goes_out_expired() -> None:
    svc = VlmService(Instant(), latency=LatencyModel(LatencySpec(fixed_ms=800), "vlm", 0))
    svc.tick(0, [request(1, deadline_ms=600)])
    assert published(svc, 1000) == [(600, 1, "expired")]


def test_latency_from_a_run_is_its_measured_p50_and_spread_per_kind(tmp_path: Path) -> None:
    (tmp_path / "summary.json").write_text(json.dumps(
        {"vlm_latency_ms_by_kind": {"verify": {"p50": 1000.0, "p95": 2000.0, "n": 9}, "choose": {"p50": None}}}))
    spec = VlmStage.latency_from_run(tmp_path, "vlm")
    assert list(spec.kinds) == ["verify"]
    assert spec.kinds["verify"].lognormal.median_ms == 1000.0
    assert abs(spec.kinds["verify"].lognormal.sigma - 0.4214) < 1e-3
    assert VlmStage.latency_from_run(tmp_path / "none", "vlm") is None
