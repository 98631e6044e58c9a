"""The `openai` backend: any OpenAI-compatible server (vLLM, llama.cpp's server, Ollama) through the
`openai` client. Yes/no questions are one call each with temperature 0, `max_tokens` 1 and the
first token's top-20 logprobs; the alias list is one short generation. A request's picture (verify:
the candidate's view with its red box) goes through chat as an image part after the text, a PNG
data URL (`image_format`), with the paper's prompt; `completions` and `images: false` send words only.
Every call's timeout is the smaller of `timeout_s` and the time left to the request's deadline, and
a call that timed out, could not connect or met a 5xx/429 is retried at most `retries` times while time is left.

Errors: a 4xx (bad request, context overflow, unknown model, auth) or a content-filter stop is
`refused` (the server declined to answer: asking again gets the same); no connection, a dropped
one, 429 or 502-504 `unavailable`; the client's timeout `timeout`; a reply without the first
token's top logprobs, or whose first token does not answer by scoring.py's rule, `malformed`;
any other 5xx, and anything else, `backend`.
"""

from __future__ import annotations

import base64
import time
from typing import Any, Literal

import cv2
import numpy as np
from pydantic import Field

from stages.vlm.backends.base import Job, ModelBackend, ModelConfig
from stages.vlm.errors import VlmFailure
from stages.vlm.scoring import choice_from_number_top, p_yes_from_top, top_pairs


class OpenAIConfig(ModelConfig):
    name: Literal["openai"] = "openai"
    base_url: str = "http://127.0.0.1:8000/v1"
    model: str = "gemma3-270m"
    api_key: str = "none"
    endpoint: Literal["chat", "completions"] = "chat"  # completions: raw prompt, text only
    timeout_s: float = Field(default=5.0, gt=0)
    retries: int = Field(default=1, ge=0, le=5)
    retry_backoff_s: float = Field(default=0.2, ge=0)
    top_logprobs: int = Field(default=20, ge=1, le=20)
    concurrency: int = Field(default=1, ge=1, le=16)  # requests in flight at once (vLLM batches them)
    images: bool = True  # chat: show a request's picture to the model (False: a text-only model, words only)
    image_format: Literal["png", "jpeg"] = "png"  # png: lossless, what the planner drew arrives as drawn
    jpeg_quality: int = Field(default=90, ge=10, le=100)

    def build(self, threads: int = 1) -> OpenAIBackend:
        return OpenAIBackend(self)


def image_part(rgb: np.ndarray, fmt: str = "png", quality: int = 90) -> dict:
    """An RGB uint8 picture as a chat content part: a PNG (or JPEG) data URL. The one place a picture
    becomes base64: inside the pipeline it is an array in shared memory."""
    ext, params = (".png", []) if fmt == "png" else (".jpg", [int(cv2.IMWRITE_JPEG_QUALITY), quality])
    ok, buf = cv2.imencode(ext, np.ascontiguousarray(rgb[..., ::-1]), params)
    if not ok:
        raise VlmFailure("backend", f"the picture could not be encoded as {fmt}")
    mime = "image/png" if fmt == "png" else "image/jpeg"
    return {"type": "image_url", "image_url": {"url": f"data:{mime};base64," + base64.b64encode(buf).decode()}}


class OpenAIBackend(ModelBackend):
    name = "openai"

    def __init__(self, cfg: OpenAIConfig):
        import openai  # imported here: the other backends run without it

        self.cfg = cfg
        self.openai = openai
        # no retries of the client's own (it would back off for seconds past the deadline): ours below
        self.client = openai.OpenAI(base_url=cfg.base_url, api_key=cfg.api_key, timeout=cfg.timeout_s, max_retries=0)

    @property
    def concurrency(self) -> int:  # type: ignore[override]
        return self.cfg.concurrency

    @property
    def sees_images(self) -> bool:  # type: ignore[override]
        return self.cfg.images and self.cfg.endpoint == "chat"

    # ---- the two primitives ------------------------------------------------------------------------
    def p_yes(self, prompt: str, job: Job) -> float:
        resp = self._call(prompt, job, max_tokens=1, logprobs=True)
        return p_yes_from_top(first_token_top(resp))

    def number(self, prompt: str, job: Job, n: int) -> tuple[int, list[float]]:
        resp = self._call(prompt, job, max_tokens=1, logprobs=True)
        return choice_from_number_top(first_token_top(resp), n)

    def generate(self, prompt: str, job: Job, max_tokens: int) -> str:
        resp = self._call(prompt, job, max_tokens=max_tokens, logprobs=False)
        return reply_text(resp)

    # ---- one call with bounded retries ---------------------------------------------------------------
    def _call(self, prompt: str, job: Job, max_tokens: int, logprobs: bool) -> Any:
        attempts = 1 + self.cfg.retries
        last: VlmFailure | None = None
        for attempt in range(attempts):
            job.check()
            left = job.seconds_left()
            if left <= 0.05:
                raise last or VlmFailure("timeout", "no time left before the request's deadline")
            try:
                resp = self._request(prompt, job, max_tokens, logprobs, timeout=min(self.cfg.timeout_s, left))
                finish = getattr(resp.choices[0], "finish_reason", None) if resp.choices else None
                if finish == "content_filter":
                    raise VlmFailure("refused", "the server filtered the answer (finish_reason content_filter)")
                return resp
            except self.openai.APITimeoutError:
                last = VlmFailure("timeout", f"no answer within {min(self.cfg.timeout_s, left):.2f} s")
            except self.openai.APIConnectionError as exc:
                last = VlmFailure("unavailable", f"cannot reach {self.cfg.base_url}: {exc.__cause__ or exc}")
            except self.openai.APIStatusError as exc:
                code = exc.status_code
                if code == 429 or code >= 500:
                    kind = "unavailable" if code in (429, 502, 503, 504) else "backend"
                    last = VlmFailure(kind, f"server answered {code}: {_brief(exc)}")
                else:
                    raise VlmFailure("refused", f"server refused the request ({code}): {_brief(exc)}") from None
            if attempt + 1 < attempts:
                time.sleep(min(self.cfg.retry_backoff_s, max(0.0, job.seconds_left() - 0.05)))
        assert last is not None
        raise last

    def _request(self, prompt: str, job: Job, max_tokens: int, logprobs: bool, timeout: float) -> Any:
        common: dict[str, Any] = {"model": self.cfg.model, "temperature": 0.0, "max_tokens": max_tokens,
                                  "timeout": timeout}
        if self.cfg.endpoint == "completions":
            if logprobs:
                common["logprobs"] = self.cfg.top_logprobs
            return self.client.completions.create(prompt=prompt, **common)
        content: Any = prompt
        if job.image is not None and self.sees_images:
            content = [{"type": "text", "text": prompt},
                       image_part(job.image, self.cfg.image_format, self.cfg.jpeg_quality)]
        if logprobs:
            common.update(logprobs=True, top_logprobs=self.cfg.top_logprobs)
        return self.client.chat.completions.create(
            messages=[{"role": "user", "content": content}], **common)

    def close(self) -> None:
        self.client.close()


def first_token_top(resp: Any) -> list[tuple[str, float]]:
    """The first generated token's top (token, logprob) pairs, from a chat or a completions reply."""
    if not getattr(resp, "choices", None):
        raise VlmFailure("malformed", "the reply has no choices")
    lp = getattr(resp.choices[0], "logprobs", None)
    if lp is None:
        raise VlmFailure("malformed", "the reply has no logprobs")
    content = getattr(lp, "content", None)
    if content:  # chat
        top = [(t.token, t.logprob) for t in (content[0].top_logprobs or [])]
    elif getattr(lp, "top_logprobs", None):  # completions
        top = top_pairs(lp.top_logprobs[0] or {})
    else:
        raise VlmFailure("malformed", "the reply's logprobs hold no first token")
    if not top:  # the sampled token alone says nothing of how likely the other answer was
        raise VlmFailure("malformed", "the reply's first token has no top_logprobs")
    return top


def reply_text(resp: Any) -> str:
    if not getattr(resp, "choices", None):
        raise VlmFailure("malformed", "the reply has no choices")
    c = resp.choices[0]
    msg = getattr(c, "message", None)
    text = msg.content if msg is not None else getattr(c, "text", None)
    if not text:
        raise VlmFailure("malformed", "the reply is empty")
    return str(text)


def _brief(exc: Exception) -> str:
    return " ".join(str(exc).split())[:160]
