"""The VLM stage: a thin adapter from the `requests` ring to `VlmService` and back to `answers`.

Runs on a timer (e.g. `rate_hz: 20`). Each step hands the ring's new requests (stamped with their
write time; with their picture, the used `image.h` x `image.w` corner of the ring's `image` array,
copied, when the ring carries pictures) and the newest `truth` to the service, and publishes at most one answer (a burst
drains one per step: its tests pin that rule; the runtime would take a list). The model runs in a worker
thread, so a step takes a fraction of a millisecond whatever the backend is doing (p99 ~3 ms here).

`backend` chooses the implementation by name, with its own config beside the name:
`backend: {name: oracle, median_ms: 800}` (`backend: oracle` is short for `{name: oracle}`);
`local` (LocalConfig), `openai` (OpenAIConfig) or `oracle` (OracleConfig, a STAND-IN).

Figures, all from the service's `Stats` (the one count of the VLM's work):
- the results hook, every `results_every_s` and at teardown: `vlm_backend`, `vlm_answered`,
  `vlm_failed` and `Stats.fields()` (the whole run's, and per episode under `vlm_episodes`);
- the `episodes` records, one row per episode seen (in a request or the truth), written when the
  episode changes and at teardown (a row written again when later answers of it came in):
  `vlm_calls` requests answered, by request kind (an answer or an error notice, one per request);
  `vlm_errors` error answers, by error kind (expired, superseded, unavailable, ...);
  `vlm_latency_p50_ms`, `vlm_latency_p95_ms` stamp-to-publish latency of the answers served
  (error answers not included; None when there was none);
  `vlm_expired` requests answered `expired` (their deadline passed before an answer was out).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from pydantic import BaseModel, Field

from pipeline.choice import Choice
from pipeline.latency import LatencySpec, Lognormal
from pipeline.stage import Column, Inputs, Out, Outputs, Received, Stage, StageContext, StageParams
from stages.common import messages as m
from stages.vlm.backends.local import LocalConfig
from stages.vlm.backends.openai_api import OpenAIConfig
from stages.vlm.backends.oracle import OracleConfig
from stages.vlm.queue import Pending
from stages.vlm.service import VlmService

BackendChoice = Choice(LocalConfig, OpenAIConfig, OracleConfig)


class VlmParams(StageParams):
    backend: BackendChoice = Field(default_factory=LocalConfig)
    results_every_s: float = Field(default=2.0, gt=0)


def picture(r: Received) -> np.ndarray | None:
    """A request's picture: the used corner of its `image` array (copied: the ring's cell is reused), or None."""
    im = r.meta.image
    if im is None or "image" not in r.arrays:
        return None
    return np.array(r.arrays["image"][: im.h, : im.w], np.uint8, copy=True)


COLUMNS = [Column("vlm_backend", "vlm"), Column("vlm_answered", "answers"), Column("vlm_failed", "errors"),
           Column("vlm_latency_p50_ms", "vlm p50 ms", ".0f"), Column("vlm_latency_p95_ms", "vlm p95 ms", ".0f")]


class VlmStage(Stage):
    Params = VlmParams
    own_latency = True  # lockstep: a step commits at once; each request's latency is drawn (the service)

    reads = {"requests": m.VLM_REQUESTS, "truth": m.TRUTH.optional()}
    writes = {"answers": m.VLM_ANSWERS}

    @classmethod
    def latency_from_run(cls, run_dir: Path, stage: str) -> LatencySpec | None:
        """Each request kind's latency as that run measured it (its summary's p50 and p95 per kind), as a
        lognormal: median p50, sigma ln(p95 / p50) / 1.645."""
        try:
            by_kind = json.loads((run_dir / "summary.json").read_text()).get("vlm_latency_ms_by_kind") or {}
        except (OSError, json.JSONDecodeError):
            return None
        kinds = {k: LatencySpec(lognormal=Lognormal(median_ms=v["p50"], sigma=round(math.log(max(v["p95"], v["p50"]) /
                                                                                             v["p50"]) / 1.645, 4)))
                 for k, v in by_kind.items() if v.get("p50") and v.get("p95")}
        return LatencySpec(kinds=kinds) if kinds else None

    @classmethod
    def check(cls, params: BaseModel) -> None:
        params.backend.check()  # e.g. the local backend refuses a missing GGUF at graph check

    def setup(self, ctx: StageContext) -> None:
        self.p: VlmParams = ctx.params
        if self.p.backend.stand_in:
            ctx.log.warning("vlm backend %r is a STAND-IN: it answers from the simulator's ground truth",
                            self.p.backend.name)
        self.service = VlmService(self.p.backend.build(threads=max(1, ctx.threads)), ctx.log,
                                  latency=ctx.latency if ctx.lockstep else None)
        self._last_results: int | None = None  # results go out on the first step, then every results_every_s
        self.episode: int | None = None  # the newest episode seen in a request or the truth
        self.seen: list[int] = []  # every episode seen, in order
        self.reported: dict[int, int] = {}  # episode -> answers counted when its row was written

    def step(self, inputs: Inputs) -> Outputs | None:
        now = self.ctx.now_ns()
        reqs = inputs.get("requests") or []
        truth = inputs.get("truth")
        for index in [*(r.meta.index for r in reqs), *([truth.meta.index] if truth else [])]:
            self._see(index)
        self.service.tick(now, [Pending(r.meta, r.write_ns, picture(r)) for r in reqs], truth.meta if truth else None)
        answer = self.service.pop_answer(self.ctx.now_ns())
        if self._last_results is None or self.ctx.now_ns() - self._last_results >= self.p.results_every_s * 1e9:
            self.write_results()
        return {"answers": Out({}, answer)} if answer is not None else None

    def _see(self, index: int) -> None:
        """A request's or the truth's episode. A newer one than the current one is the episode change
        (the run's episode indices only grow: a late request of an earlier one is not)."""
        if index < 0:
            return
        if index not in self.seen:
            self.seen.append(index)
        if self.episode is None or index > self.episode:
            self.episode = index
            self.write_episodes()  # the rows of the episodes before it

    def write_episodes(self, final: bool = False) -> None:
        """A row of VLM figures (the docstring's keys) for each episode seen but the current one (every
        one when `final`), unless its row was written already and no answer of it came in since."""
        for index in self.seen:
            if index == self.episode and not final:
                continue
            e = self.service.stats.episode(index)
            answered = sum(e["vlm_calls"].values())
            if self.reported.get(index) == answered:
                continue
            self.reported[index] = answered
            self.ctx.write_record("episodes", index, {**e, "vlm_expired": e["vlm_errors"].get("expired", 0)})

    def write_results(self) -> None:
        self._last_results = self.ctx.now_ns()
        s = self.service.stats
        b = self.p.backend
        fields = {"vlm_backend": b.name + (" (stand-in)" if b.stand_in else ""),
                  "vlm_answered": sum(s.calls.values()) - sum(s.errors.values()),
                  "vlm_failed": sum(s.errors.values()), **s.fields()}
        self.ctx.write_results(fields, COLUMNS)

    def teardown(self) -> None:
        self.service.close()
        self.write_results()
        self.write_episodes(final=True)
