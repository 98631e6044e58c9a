"""Why a request got no answer: the error kinds of `VlmAnswerMeta.error`, raised by backends."""

from __future__ import annotations

from typing import get_args

from stages.common.messages import VlmError

ERROR_KINDS: tuple[str, ...] = get_args(VlmError)


class VlmFailure(Exception):
    """A backend could not answer: `kind` is one of the answer's error kinds (malformed, refused,
    timeout, unavailable, backend); the message says why in one line."""

    def __init__(self, kind: VlmError, message: str):
        super().__init__(message)
        if kind not in ERROR_KINDS:
            raise ValueError(f"unknown VLM error kind {kind!r}")
        self.kind: VlmError = kind


class Cancelled(Exception):
    """The request was expired or superseded while a backend worked on it: its result is dropped."""
