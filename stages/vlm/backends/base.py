"""The one interface every backend implements, and what it is handed and returns.

A backend answers one request at a time in `answer(job)` (blocking: the stage runs it in a worker
thread, or inline for a backend that says it is `inline`). It raises `VlmFailure` with an error
kind when it cannot answer, and checks `job.cancelled` between its model calls so a request that
expires or is superseded meanwhile stops early (`Cancelled`).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from stages.common.messages import TruthMeta, VlmRequestMeta
from stages.vlm import prompts
from stages.vlm.errors import Cancelled, VlmFailure
from stages.vlm.scoring import choice_from_scores, parse_alias_list


@dataclass
class Job:
    """One request being served: the request, its stamp (the ring's write time, monotonic ns), the
    newest truth (for the oracle stand-in only) and a flag the stage sets to call it off."""

    request: VlmRequestMeta
    stamp_ns: int
    truth: TruthMeta | None = None
    image: np.ndarray | None = None  # RGB uint8; the request ring carries none today
    cancelled: threading.Event = field(default_factory=threading.Event)

    def check(self) -> None:
        if self.cancelled.is_set():
            raise Cancelled()

    def seconds_left(self) -> float:
        return (self.request.deadline_ns - time.monotonic_ns()) / 1e9


@dataclass
class Result:
    """A backend's answer; the stage turns it into a `VlmAnswerMeta`."""

    p_yes: float | None = None
    choice: int | None = None
    probs: list[float] = field(default_factory=list)
    synonyms: list[str] = field(default_factory=list)
    ready_ns: int = 0  # not before this monotonic time (the oracle's emulated latency); 0: at once


class Backend:
    """Base of the backends: `verify`, `choose` and `synonyms` in terms of two primitives, a yes/no
    score of one prompt and a short generation, so each backend implements only those."""

    name = "base"
    inline = False  # True: cheap, answered in the stage's own step (the oracle stand-in)
    concurrency = 1  # jobs in flight at once
    in_process = False  # True: the model lives in this process (close() waits for its running call)
    synonym_keep = 0.5  # a checked synonym is kept above this p_yes
    style = "instruct"  # the prompts' style (prompts.STYLES): instructions, or few-shot for a base model

    def p_yes(self, prompt: str, job: Job) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    def generate(self, prompt: str, job: Job, max_tokens: int) -> str:  # pragma: no cover - abstract
        raise NotImplementedError

    def answer(self, job: Job) -> Result:
        r = job.request
        if r.kind == "verify":
            if not r.candidates:
                raise VlmFailure("refused", f"verify request {r.id} has no candidate to verify")
            return Result(p_yes=self.p_yes(prompts.verify_prompt(r.target, r.candidates[0], r.text, self.style), job))
        if r.kind == "choose":
            if not r.candidates:
                raise VlmFailure("refused", f"choose request {r.id} has no candidates")
            scores = []
            for cand in r.candidates:  # one yes/no per candidate: any number of them, no digit tokens
                job.check()
                scores.append(self.p_yes(prompts.frontier_prompt(r.target, cand, r.text, self.style), job))
            choice, probs = choice_from_scores(scores)
            return Result(choice=choice, probs=probs)
        return self.synonyms(job)

    def synonyms(self, job: Job) -> Result:
        """No candidates: propose up to two aliases (generated list). Candidates: check each one
        (yes/no), keep those above `synonym_keep`; `probs` holds every candidate's p_yes."""
        r = job.request
        if not r.candidates:
            text = self.generate(prompts.synonyms_prompt(r.target, self.style), job, max_tokens=self.synonym_tokens)
            return Result(synonyms=parse_alias_list(text, r.target))
        probs = []
        for cand in r.candidates:
            job.check()
            probs.append(self.p_yes(prompts.synonym_check_prompt(r.target, cand, self.style), job))
        keep = [c for c, p in zip(r.candidates, probs, strict=True) if p > self.synonym_keep]
        return Result(synonyms=keep, probs=probs)

    synonym_tokens = 32

    def close(self) -> None:
        """Release the model or the connection."""
