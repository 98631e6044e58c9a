"""The VLM stage: a thin adapter from the `requests` ring to `VlmService` and back to `answers`.

Runs on a timer (e.g. `rate_hz: 20`). Each step hands the ring's new requests (stamped with their
write time) and the newest `truth` to the service, and publishes at most one answer (the runtime
writes one message per port per step; a burst drains one per step). The model runs in a worker
thread, so a step takes a fraction of a millisecond whatever the backend is doing (p99 ~3 ms here). Figures (calls and
errors by kind, latency p50/p95, per episode) go to the results hook every `results_every_s`.
"""

from __future__ import annotations

import time
from typing import Literal

from pydantic import BaseModel, Field

from pipeline.stage import Column, Inputs, Out, Outputs, Stage, StageContext, StageParams
from stages.common import messages as m
from stages.vlm.backends.base import Backend
from stages.vlm.backends.local import LocalConfig
from stages.vlm.backends.openai_api import OpenAIConfig
from stages.vlm.backends.oracle import OracleConfig
from stages.vlm.queue import Pending
from stages.vlm.service import VlmService


class VlmParams(StageParams):
    backend: Literal["local", "openai", "oracle"] = "local"
    local: LocalConfig = LocalConfig()
    openai: OpenAIConfig = OpenAIConfig()
    oracle: OracleConfig = OracleConfig()  # a STAND-IN answering from the privileged truth
    results_every_s: float = Field(default=2.0, gt=0)


def make_backend(p: VlmParams, threads: int = 1) -> Backend:
    if p.backend == "local":
        from stages.vlm.backends.local import LocalBackend

        return LocalBackend(p.local, threads=threads)
    if p.backend == "openai":
        from stages.vlm.backends.openai_api import OpenAIBackend

        return OpenAIBackend(p.openai)
    from stages.vlm.backends.oracle import OracleBackend

    return OracleBackend(p.oracle)


COLUMNS = [Column("vlm_backend", "vlm"), Column("vlm_answered", "answers"), Column("vlm_failed", "errors"),
           Column("vlm_latency_p50_ms", "vlm p50 ms", ".0f"), Column("vlm_latency_p95_ms", "vlm p95 ms", ".0f")]


class VlmStage(Stage):
    Params = VlmParams

    reads = {"requests": m.VLM_REQUESTS, "truth": m.TRUTH.optional()}
    writes = {"answers": m.VLM_ANSWERS}

    @classmethod
    def check(cls, params: BaseModel) -> None:
        if params.backend == "local":
            from stages.vlm.backends.local import model_path

            model_path(params.local)  # refuses a missing GGUF at graph check

    def setup(self, ctx: StageContext) -> None:
        self.p: VlmParams = ctx.params
        if self.p.backend == "oracle":
            ctx.log.warning("vlm backend 'oracle' is a STAND-IN: it answers from the simulator's ground truth")
        self.service = VlmService(make_backend(self.p, threads=max(1, ctx.threads)), ctx.log)
        self._last_results = 0.0

    def step(self, inputs: Inputs) -> Outputs | None:
        now = self.ctx.now_ns()
        reqs = inputs.get("requests") or []
        truth = inputs.get("truth")
        self.service.tick(now, [Pending(r.meta, r.write_ns) for r in reqs], truth.meta if truth else None)
        answer = self.service.pop_answer(self.ctx.now_ns())
        if time.monotonic() - self._last_results >= self.p.results_every_s:
            self.write_results()
        return {"answers": Out({}, answer)} if answer is not None else None

    def write_results(self) -> None:
        self._last_results = time.monotonic()
        s = self.service.stats
        fields = {"vlm_backend": self.p.backend + (" (stand-in)" if self.p.backend == "oracle" else ""),
                  "vlm_answered": sum(s.calls.values()) - sum(s.errors.values()),
                  "vlm_failed": sum(s.errors.values()), **s.fields()}
        self.ctx.write_results(fields, COLUMNS)

    def teardown(self) -> None:
        self.service.close()
        self.write_results()
