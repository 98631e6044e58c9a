"""The one interface every backend implements, and what it is handed and returns.

A backend answers one request at a time in `answer(job)` (blocking: the stage runs it in a worker
thread, or inline for a backend that says it is `inline`). It raises `VlmFailure` with an error
kind when it cannot answer, and checks `job.cancelled` between its model calls so a request that
expires or is superseded meanwhile stops early (`Cancelled`).

Each backend has its own config class (a `BackendConfig` with a `name` literal: the VLM stage's
`backend` param chooses among them by that name); the config builds its backend (`build`, which
imports the backend's libraries only then) and the backend keeps it as `self.cfg` and reads from it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from stages.common.messages import TruthMeta, VlmRequestMeta
from stages.vlm import prompts
from stages.vlm.errors import Cancelled, VlmFailure
from stages.vlm.scoring import choice_from_scores, parse_alias_list

MAX_NUMBERED = 9  # a choose shown as numbered panels is answered by one digit: more candidates go as words


@dataclass
class Job:
    """One request being served: the request, its stamp (the ring's write time, monotonic ns), the
    newest truth (for the oracle stand-in only) and a flag the stage sets to call it off."""

    request: VlmRequestMeta
    stamp_ns: int
    truth: TruthMeta | None = None
    image: np.ndarray | None = None  # the request's picture (RGB uint8), when it carries one
    cancelled: threading.Event = field(default_factory=threading.Event)
    now_ns: Callable[[], int] = time.monotonic_ns  # the run's clock (lockstep: the request's virtual start)

    def check(self) -> None:
        if self.cancelled.is_set():
            raise Cancelled()

    def seconds_left(self) -> float:
        return (self.request.deadline_ns - self.now_ns()) / 1e9


@dataclass
class Result:
    """A backend's answer; the stage turns it into a `VlmAnswerMeta`."""

    p_yes: float | None = None
    choice: int | None = None
    probs: list[float] = field(default_factory=list)
    synonyms: list[str] = field(default_factory=list)
    ready_ns: int = 0  # not before this monotonic time (the oracle's emulated latency); 0: at once


class BackendConfig(BaseModel):
    """Base of the backends' configs: each adds `name: Literal[...]` (what the YAML chooses it by)."""

    model_config = ConfigDict(extra="forbid")

    stand_in: ClassVar[bool] = False  # True: answers from the privileged truth, not a model (the oracle)

    def check(self) -> None:
        """Refuse at graph check what would fail at setup (a ValueError naming the field)."""

    def build(self, threads: int = 1) -> Backend:  # pragma: no cover - abstract
        raise NotImplementedError


class ModelConfig(BackendConfig):
    """What every backend that asks a language model shares (`ModelBackend`)."""

    synonym_max_tokens: int = Field(default=32, ge=4)  # the alias list's generation
    synonym_keep: float = Field(default=0.5, ge=0, le=1)  # a checked synonym is kept above this p_yes
    prompt_style: Literal["instruct", "fewshot"] = "instruct"  # prompts.STYLES: instructions, or few-shot
    # for a base model


class Backend:
    """What the service drives: `answer(job)` in a worker thread (or inline), `close()` at the end."""

    name = "base"
    inline = False  # True: cheap, answered in the stage's own step (the oracle stand-in)
    concurrency = 1  # jobs in flight at once
    in_process = False  # True: the model lives in this process (close() waits for its running call)
    sees_images = False  # True: a request's picture is shown to the model (else it gets the words alone)

    def answer(self, job: Job) -> Result:  # pragma: no cover - abstract
        raise NotImplementedError

    def close(self) -> None:
        """Release the model or the connection."""


class ModelBackend(Backend):
    """A backend over a language model: `verify`, `choose` and `synonyms` in terms of two primitives,
    a yes/no score of one prompt and a short generation, so each model backend implements only those."""

    cfg: ModelConfig

    def p_yes(self, prompt: str, job: Job) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    def generate(self, prompt: str, job: Job, max_tokens: int) -> str:  # pragma: no cover - abstract
        raise NotImplementedError

    def number(self, prompt: str, job: Job, n: int) -> tuple[int, list[float]]:  # pragma: no cover - abstract
        """A backend that `sees_images`: the chosen number's index and a probability per number 1..n."""
        raise NotImplementedError

    def answer(self, job: Job) -> Result:
        r = job.request
        style = self.cfg.prompt_style
        if r.kind == "verify":
            if not r.candidates:
                raise VlmFailure("refused", f"verify request {r.id} has no candidate to verify")
            if job.image is not None and self.sees_images:
                return Result(p_yes=self.p_yes(prompts.verify_image_prompt(r.target, r.competing), job))
            return Result(p_yes=self.p_yes(prompts.verify_prompt(r.target, r.candidates[0], r.text, style), job))
        if r.kind == "choose":
            if not r.candidates:
                raise VlmFailure("refused", f"choose request {r.id} has no candidates")
            if job.image is not None and self.sees_images and len(r.candidates) <= MAX_NUMBERED:
                # one numbered panel per candidate: one question, answered by one digit token
                choice, probs = self.number(prompts.frontier_image_prompt(r.target, len(r.candidates)), job,
                                            len(r.candidates))
                return Result(choice=choice, probs=probs)
            scores = []
            for cand in r.candidates:  # one yes/no per candidate: any number of them, no digit tokens
                job.check()
                scores.append(self.p_yes(prompts.frontier_prompt(r.target, cand, r.text, style), job))
            choice, probs = choice_from_scores(scores)
            return Result(choice=choice, probs=probs)
        return self.synonyms(job)

    def synonyms(self, job: Job) -> Result:
        """No candidates: propose up to two aliases (generated list). Candidates: check each one
        (yes/no), keep those above `synonym_keep`; `probs` holds every candidate's p_yes."""
        r = job.request
        style = self.cfg.prompt_style
        if not r.candidates:
            text = self.generate(prompts.synonyms_prompt(r.target, style), job, max_tokens=self.cfg.synonym_max_tokens)
            return Result(synonyms=parse_alias_list(text, r.target))
        probs = []
        for cand in r.candidates:
            job.check()
            probs.append(self.p_yes(prompts.synonym_check_prompt(r.target, cand, style), job))
        keep = [c for c, p in zip(r.candidates, probs, strict=True) if p > self.cfg.synonym_keep]
        return Result(synonyms=keep, probs=probs)
