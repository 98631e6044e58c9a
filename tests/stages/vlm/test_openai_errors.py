"""The `openai` backend with its shipped defaults (chat, retries 1, timeout 5 s) against a scripted
OpenAI-compatible server on 127.0.0.1 (helpers.FakeOpenAI, the standard library's http.server):
first tokens that do not answer, a content filter, 429 and 5xx retried a bounded number of times,
and the server killed while it holds a request."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Iterator

import pytest

from stages.common.messages import VlmAnswerMeta
from stages.vlm.backends.openai_api import OpenAIBackend, OpenAIConfig
from stages.vlm.service import VlmService
from stages.vlm.stage import VlmStage
from tests.stages.vlm.helpers import (
    MODEL_ALIAS,
    FakeOpenAI,
    Reply,
    chat_reply,
    content_filter_reply,
    error_reply,
    req,
    serve,
    start_fake_process,
)

CANDIDATE = ["a bed (detector score 0.82), 2.1 m ahead"]


@pytest.fixture
def fake() -> Iterator[FakeOpenAI]:
    server = FakeOpenAI([chat_reply({" Yes": 0.8, " No": 0.15})])
    yield server
    server.stop()


def ask(server: FakeOpenAI, replies: list[Reply], **cfg) -> tuple[VlmAnswerMeta, VlmService]:
    """One verify question through the service, the server scripted with `replies`; the defaults but
    the address (and what `cfg` changes)."""
    server.replies, server.received[:] = replies, []
    svc = VlmService(OpenAIBackend(OpenAIConfig(base_url=server.base_url, model=MODEL_ALIAS, **cfg)))
    a = serve(svc, "verify", CANDIDATE, deadline_s=10)
    svc.close()
    return a, svc


@pytest.mark.parametrize("top, want", [
    ({" Yes": 0.8, " No": 0.15}, 0.842),  # a clean answer
    ({" No": 0.7, " Yes": 0.2}, 0.222),
    ({" Yes": 0.55, "I": 0.4}, 1.0),  # yes on top with the majority, no absent from the list: the rule says yes
    ({"Sorry": 0.97, " Yes": 0.02}, "malformed"),  # refusal-like: read as 1.00 before
    ({"I": 0.6, " Yes": 0.25, " yes": 0.1}, "malformed"),  # no absent, yes not on top
    ({" Yes": 0.3, "I": 0.29, "It": 0.2}, "malformed"),  # yes on top, no absent, no majority
    ({}, "malformed"),  # empty top_logprobs: the sampled " Yes" (p 0.4) alone read 1.00 before
])
def test_first_tokens_through_the_wire(fake: FakeOpenAI, top: dict[str, float], want) -> None:
    a, svc = ask(fake, [chat_reply(top)])
    if want == "malformed":
        assert (a.error, a.p_yes) == ("malformed", None)
        assert svc.stats.errors == {"malformed": 1}
    else:
        assert a.error is None and round(a.p_yes, 3) == want
    assert len(fake.received) == 1  # an answer, right or malformed, is not retried
    sent = fake.received[0]
    assert (sent["max_tokens"], sent["logprobs"], sent["top_logprobs"], sent["temperature"]) == (1, True, 20, 0.0)


def test_a_content_filter_is_refused_and_not_retried(fake: FakeOpenAI) -> None:
    # refused, not malformed: the server declined to answer (a policy, the same on every try), where a
    # malformed answer is the model answering something else
    a, _ = ask(fake, [content_filter_reply()])
    assert (a.error, a.p_yes) == ("refused", None)
    assert len(fake.received) == 1


@pytest.mark.parametrize("status, kind", [(429, "unavailable"), (503, "unavailable"), (500, "backend"),
                                          (502, "unavailable")])
def test_429_and_5xx_are_retried_up_to_retries_then_an_error(fake: FakeOpenAI, status: int, kind: str) -> None:
    a, _ = ask(fake, [error_reply(status)])  # the shipped retries: 1
    assert (a.error, a.p_yes) == (kind, None)
    assert len(fake.received) == 2  # the first try and one retry
    a, _ = ask(fake, [error_reply(status)], retries=3, retry_backoff_s=0.0)
    assert a.error == kind and len(fake.received) == 4


def test_a_retry_that_succeeds_is_an_answer(fake: FakeOpenAI) -> None:
    a, svc = ask(fake, [error_reply(429), chat_reply({" Yes": 0.8, " No": 0.15})])
    assert a.error is None and round(a.p_yes, 3) == 0.842 and len(fake.received) == 2
    assert svc.stats.errors == {}


def test_a_4xx_is_refused_at_once(fake: FakeOpenAI) -> None:
    a, _ = ask(fake, [error_reply(400, "context overflow")])
    assert a.error == "refused" and len(fake.received) == 1


def records(run_dir) -> dict[int, dict]:
    rows = [json.loads(ln) for ln in (run_dir / "records" / "episodes" / "test.jsonl").read_text().splitlines()]
    return {r.pop("key"): r for r in rows}


def run(stage: VlmStage, id: int | None, timeout_s: float = 20) -> VlmAnswerMeta:
    """Step the stage (with a new verify request `id` on the first step, if any) until it publishes."""
    inputs = {"requests": [req(id, "verify", deadline_s=10, seq=id)] if id is not None else [], "truth": None}
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        out = stage.step(inputs)
        inputs = {"requests": [], "truth": None}
        if out:
            return out["answers"].meta
        time.sleep(0.01)
    raise AssertionError("no answer")


def test_malformed_answers_are_counted_in_the_episode_row_and_logged_sparingly(
        fake: FakeOpenAI, tmp_path, caplog: pytest.LogCaptureFixture) -> None:
    fake.replies = [chat_reply({"Sorry": 0.97, " Yes": 0.02})]
    s = VlmStage.for_test({"backend": {"name": "openai", "base_url": fake.base_url, "model": MODEL_ALIAS}},
                          run_dir=tmp_path)
    with caplog.at_level(logging.WARNING):
        answers = [run(s, i) for i in range(1, 6)]
    s.teardown()
    assert [(a.error, a.p_yes) for a in answers] == [("malformed", None)] * 5
    assert records(tmp_path)[0]["vlm_errors"] == {"malformed": 5}
    logged = [r for r in caplog.records if "malformed" in r.getMessage()]
    assert 1 <= len(logged) <= 3 and "Sorry" in logged[0].getMessage()  # says why, and not every time


def test_the_server_killed_while_it_holds_a_request(tmp_path) -> None:
    held = chat_reply({" Yes": 0.8, " No": 0.15})
    held.delay_s = 60  # far past the 5 s timeout: only the kill ends it
    server = start_fake_process([held])
    s = VlmStage.for_test({"backend": {"name": "openai", "base_url": server.base_url, "model": MODEL_ALIAS}},
                          run_dir=tmp_path)
    try:
        assert s.step({"requests": [req(1, "verify", deadline_s=10)], "truth": None}) is None
        server.wait_for_request(1)  # in flight: the server has read it and holds it
        t = time.monotonic()
        server.kill()
        a = run(s, None)
        assert (a.id, a.error, a.p_yes) == (1, "unavailable", None)  # the dropped connection, one retry refused
        assert time.monotonic() - t < 4  # not the 5 s timeout
        assert run(s, 2).error == "unavailable"  # the stage goes on: nobody there
        server = start_fake_process([chat_reply({" Yes": 0.8, " No": 0.15})], port=server.port)  # back
        a = run(s, 3)
        assert a.error is None and round(a.p_yes, 3) == 0.842
    finally:
        server.kill()
        s.teardown()
    assert records(tmp_path)[0]["vlm_errors"] == {"unavailable": 2}
