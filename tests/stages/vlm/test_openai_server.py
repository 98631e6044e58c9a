"""The `openai` backend against a real OpenAI-compatible server: llama.cpp's `python -m llama_cpp.server`
serving the Gemma GGUF on 127.0.0.1 (conftest.py starts and stops it, helpers.py has how). A normal answer, a malformed
one, a slow one (the client's timeout), a refused one (a 400), and the server killed mid-run."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from stages.common.messages import VlmAnswerMeta
from stages.vlm.backends.openai_api import OpenAIBackend, OpenAIConfig
from stages.vlm.queue import Pending
from stages.vlm.service import VlmService
from stages.vlm.stage import VlmStage
from tests.stages.vlm.helpers import MODEL_ALIAS, Server, req, serve, start_server

pytestmark = pytest.mark.slow

# The packaged GGUF is a base model: completions with few-shot prompts (its chat turns answer "Question")
BASE_MODEL = {"endpoint": "completions", "prompt_style": "fewshot", "model": MODEL_ALIAS}


def config(server: Server, **kw) -> OpenAIConfig:
    return OpenAIConfig(base_url=server.base_url, **{**BASE_MODEL, "timeout_s": 60, **kw})


def test_normal_answers(llama_server: Server) -> None:
    svc = VlmService(OpenAIBackend(config(llama_server)))
    yes = serve(svc, "verify", ["a bed (detector score 0.82), 2.1 m ahead"])
    no = serve(svc, "verify", ["a refrigerator (score 0.77), 2.0 m ahead, in the kitchen"], id=2)
    assert yes.error is None and no.error is None and yes.backend == "openai"
    assert 0 < no.p_yes < yes.p_yes < 1
    ch = serve(svc, "choose", ["a living room with a couch", "a small room with a sink and a bathtub", "a wall"],
               target="toilet", id=3)
    assert ch.error is None and len(ch.probs) == 3 and ch.choice == max(range(3), key=ch.probs.__getitem__)
    assert yes.latency_ms > 0
    svc.close()


def test_a_malformed_answer_is_an_error_never_a_yes(llama_server: Server) -> None:
    # through the chat endpoint this base model starts its turn with "Question": neither yes nor no
    svc = VlmService(OpenAIBackend(config(llama_server, endpoint="chat")))
    a = serve(svc, "verify", ["a bed (detector score 0.82), 2.1 m ahead"])
    assert (a.error, a.p_yes, a.choice) == ("malformed", None, None)
    assert svc.stats.errors["malformed"] == 1
    svc.close()


def test_a_slow_answer_times_out(llama_server: Server) -> None:
    svc = VlmService(OpenAIBackend(config(llama_server, timeout_s=0.3, retries=1, retry_backoff_s=0.0)))
    filler = " ".join(f"room{i} has a lamp." for i in range(40))  # ~400 tokens: seconds of prompt eval here
    t = time.monotonic()
    a = serve(svc, "verify", ["a bed (score 0.8)"], text=filler)
    assert (a.error, a.p_yes) == ("timeout", None)
    assert time.monotonic() - t < 10  # two 0.3 s attempts; generous for a shared, loaded machine
    assert svc.stats.errors["timeout"] == 1
    svc.close()


def test_a_refused_request(llama_server: Server) -> None:
    svc = VlmService(OpenAIBackend(config(llama_server, retries=2)))
    too_long = "a lamp, " * 500  # past the server's 1024-token context: it answers 400
    a = serve(svc, "verify", ["a bed (score 0.8)"], text=too_long)
    assert (a.error, a.p_yes) == ("refused", None)
    svc.close()


def test_the_server_goes_away_mid_run_and_comes_back(gguf: Path, tmp_path: Path) -> None:
    server = start_server(gguf, tmp_path / "server.log")
    port = server.port
    params = {"backend": {"name": "openai", **BASE_MODEL, "base_url": server.base_url, "timeout_s": 60}}
    s = VlmStage.for_test(params, run_dir=tmp_path)

    def run(id: int) -> VlmAnswerMeta:
        inputs = {"requests": [req(id, "verify", deadline_s=120, seq=id)], "truth": None}
        end = time.monotonic() + 150
        while time.monotonic() < end:
            out = s.step(inputs)
            inputs = {"requests": [], "truth": None}
            if out:
                return out["answers"].meta
            time.sleep(0.02)
        raise AssertionError("no answer")

    try:
        assert run(1).error is None
        server.stop()  # killed
        down = [run(2), run(3)]
        assert [(a.error, a.p_yes) for a in down] == [("unavailable", None)] * 2
        server = start_server(gguf, tmp_path / "server.log", port=port)  # the same address again
        assert run(4).error is None  # the stage went on and uses it again
    finally:
        server.stop()
        s.teardown()
    assert s.ctx.results["fields"]["vlm_errors"] == {"unavailable": 2}


def test_the_server_killed_while_a_request_is_in_flight(gguf: Path, tmp_path: Path) -> None:
    server = start_server(gguf, tmp_path / "server.log")
    svc = VlmService(OpenAIBackend(OpenAIConfig(base_url=server.base_url, **BASE_MODEL)))  # shipped timeout, retries
    filler = " ".join(f"room{i} has a lamp." for i in range(60))  # seconds of prompt eval: still in flight at 1 s
    meta = req(1, "verify", deadline_s=30).meta.model_copy(update={"candidates": ["a bed (score 0.8)"],
                                                                   "text": filler})
    svc.tick(time.monotonic_ns(), [Pending(meta, time.monotonic_ns())])
    try:
        time.sleep(1.0)
        assert svc.flights and svc.pop_answer(time.monotonic_ns()) is None  # in flight, no answer yet
        server.stop()  # killed mid-request
        t = time.monotonic()
        while (a := svc.pop_answer(time.monotonic_ns())) is None and time.monotonic() - t < 10:
            svc.tick(time.monotonic_ns())
            time.sleep(0.02)
        assert a is not None and (a.error, a.p_yes) == ("unavailable", None)
        assert time.monotonic() - t < 4  # the dropped connection, not the 5 s timeout
        assert serve(svc, "verify", ["a bed"], id=2, deadline_s=10).error == "unavailable"  # it goes on
    finally:
        server.stop()
        svc.close()
