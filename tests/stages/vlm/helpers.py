"""Requests, clocks and OpenAI-compatible servers for the VLM tests (shared by the test modules and
conftest.py, which none of them imports): llama.cpp's real server (`start_server`), and a small
scripted one from the standard library (`FakeOpenAI` in this process, `start_fake_process` in its
own process, so that a test can kill it while it holds a request)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from pipeline.stage import Received, received
from stages.common import messages as m
from stages.vlm.queue import Pending
from stages.vlm.service import VlmService

MS = 1_000_000  # ns
MODEL_ALIAS = "gemma3-270m"


def request(id: int, kind: str = "verify", index: int = 0, deadline_ms: float = 1000, stamp_ms: float = 0,
            candidates: list[str] | None = None, points: list[tuple[float, float]] | None = None,
            target: str = "bed", text: str = "") -> Pending:
    if candidates is None:
        candidates = ["a bed, score 0.8, 2 m ahead"] if kind != "synonyms" else []
    if points is None:
        points = [(0.0, 0.0)] * len(candidates)
    meta = m.VlmRequestMeta(id=id, kind=kind, index=index, target=target, text=text, candidates=candidates,
                            points=points, deadline_ns=int(deadline_ms * MS))
    return Pending(meta, int(stamp_ms * MS))


def req(id: int, kind: str = "verify", deadline_s: float = 5.0, points=((3.0, 4.0),), index: int = 0,
        seq: int = 1) -> Received:
    """A request as the stage receives it from the ring, its deadline `deadline_s` from now."""
    meta = m.VlmRequestMeta(id=id, kind=kind, index=index, target="bed", candidates=[f"thing {i}" for i in
                            range(len(points))], points=list(points),
                            deadline_ns=time.monotonic_ns() + int(deadline_s * 1e9))
    return received(meta=meta, seq=seq)


def serve(svc: VlmService, kind: str, candidates: list[str], target: str = "bed", deadline_s: float = 120,
          text: str = "", id: int = 1) -> m.VlmAnswerMeta:
    """One request through the service on the real clock, until its answer is out."""
    meta = req(id, kind, deadline_s=deadline_s, points=[(0.0, 0.0)] * len(candidates)).meta
    meta = meta.model_copy(update={"candidates": candidates, "target": target, "text": text})
    svc.tick(time.monotonic_ns(), [Pending(meta, time.monotonic_ns())])
    end = time.monotonic() + deadline_s + 30
    while time.monotonic() < end:
        svc.tick(time.monotonic_ns())
        if (a := svc.pop_answer(time.monotonic_ns())) is not None:
            return a
        time.sleep(0.02)
    raise AssertionError("no answer at all, not even an error")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Server:
    proc: subprocess.Popen
    port: int
    log: Path

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}/v1"

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()  # the test started it: killed by its own pid
            self.proc.wait(10)


def start_server(gguf: Path, log: Path, port: int | None = None, n_ctx: int = 1024, timeout_s: float = 90) -> Server:
    """Start llama.cpp's OpenAI-compatible server on 127.0.0.1 and wait until it lists its model."""
    port = port or free_port()
    cmd = [sys.executable, "-m", "llama_cpp.server", "--model", str(gguf), "--chat_format", "gemma",
           "--model_alias", MODEL_ALIAS, "--host", "127.0.0.1", "--port", str(port), "--n_ctx", str(n_ctx),
           "--n_threads", "1", "--n_threads_batch", "1"]
    with open(log, "ab") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    server = Server(proc, port, log)
    end = time.monotonic() + timeout_s  # generous: model load ~1 s, the server's imports a few s on a busy machine
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise RuntimeError(f"llama_cpp.server exited ({proc.returncode}): {log.read_text()[-800:]}")
        with contextlib.suppress(OSError, ValueError), urllib.request.urlopen(f"{server.base_url}/models",
                                                                              timeout=2) as r:
            if json.load(r).get("data"):
                return server
        time.sleep(0.2)
    server.stop()
    raise RuntimeError(f"llama_cpp.server did not come up in {timeout_s} s: {log.read_text()[-800:]}")


# ---- a scripted OpenAI-compatible server (standard library) ------------------------------------------
@dataclass
class Reply:
    """What the fake server answers one POST with: an HTTP status, a JSON body, after a delay."""

    status: int = 200
    body: dict = field(default_factory=dict)
    delay_s: float = 0.0


def chat_reply(top: dict[str, float], finish: str = "length") -> Reply:
    """A chat completion of one token whose first-token alternatives are `top` (token -> probability;
    the first is the sampled one). An empty `top`: the sampled token " Yes" at 0.4 with no alternatives."""
    sampled, p = next(iter(top.items())) if top else (" Yes", 0.4)
    alts = [{"token": t, "logprob": math.log(q), "bytes": None} for t, q in top.items()]
    content = [{"token": sampled, "logprob": math.log(p), "bytes": None, "top_logprobs": alts}]
    return Reply(200, _completion("chat.completion", {"message": {"role": "assistant", "content": sampled},
                                                      "finish_reason": finish, "logprobs": {"content": content}}))


def content_filter_reply() -> Reply:
    """The server's filter stopped the answer: no text, no logprobs (as Azure OpenAI answers)."""
    return Reply(200, _completion("chat.completion", {"message": {"role": "assistant", "content": None},
                                                      "finish_reason": "content_filter", "logprobs": None}))


def error_reply(status: int, message: str = "scripted error") -> Reply:
    return Reply(status, {"error": {"message": message, "type": "server_error", "code": status}})


def _completion(obj: str, choice: dict) -> dict:
    return {"id": "fake-1", "object": obj, "created": 0, "model": MODEL_ALIAS, "choices": [{"index": 0, **choice}]}


class FakeOpenAI:
    """A scripted OpenAI-compatible server on 127.0.0.1 (port 0: the OS picks one) in a thread of this
    process: each POST gets the next of `replies` (the last one repeats) and is kept in `received`;
    a GET says how many came (`{"received": n}`)."""

    def __init__(self, replies: list[Reply], port: int = 0):
        self.replies = list(replies)
        self.received: list[dict] = []
        self.httpd = ThreadingHTTPServer(("127.0.0.1", port), _handler(self))
        self.httpd.daemon_threads = True
        self.port = self.httpd.server_address[1]
        self.thread = threading.Thread(target=self.httpd.serve_forever, args=(0.05,), daemon=True)
        self.thread.start()

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}/v1"

    def reply(self, body: dict) -> Reply:
        self.received.append(body)
        return self.replies[min(len(self.received), len(self.replies)) - 1]

    def stop(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def _handler(server: FakeOpenAI) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"  # keep-alive, as the openai client expects

        def do_POST(self) -> None:
            body = json.loads(self.rfile.read(int(self.headers.get("Content-Length") or 0)) or b"{}")
            r = server.reply(body)
            time.sleep(r.delay_s)
            self._send(r.status, r.body)

        def do_GET(self) -> None:
            self._send(200, {"received": len(server.received)})

        def _send(self, status: int, body: dict) -> None:
            data = json.dumps(body).encode()
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def log_message(self, *args) -> None:  # quiet
            pass

    return Handler


@dataclass
class FakeProcess:
    """`FakeOpenAI` in a process of its own, which a test can kill (by its pid) mid-request."""

    proc: subprocess.Popen
    port: int

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}/v1"

    def wait_for_request(self, n: int = 1, timeout_s: float = 30) -> None:
        """Until the server has read its `n`-th request (it is then holding it, for a delayed reply)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/", timeout=2) as r:
                if json.load(r)["received"] >= n:
                    return
            time.sleep(0.02)
        raise AssertionError(f"the fake server saw no request {n} in {timeout_s} s")

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)


def start_fake_process(replies: list[Reply], port: int = 0) -> FakeProcess:
    script = json.dumps([{"status": r.status, "body": r.body, "delay_s": r.delay_s} for r in replies])
    code = ("import json, sys, threading; from tests.stages.vlm.helpers import FakeOpenAI, Reply; "
            "s = FakeOpenAI([Reply(**r) for r in json.loads(sys.argv[1])], int(sys.argv[2])); "
            "print(s.port, flush=True); threading.Event().wait()")
    proc = subprocess.Popen([sys.executable, "-c", code, script, str(port)], stdout=subprocess.PIPE, text=True,
                            cwd=Path(__file__).resolve().parents[3])
    line = proc.stdout.readline()
    if not line.strip().isdigit():
        proc.kill()
        proc.wait(10)
        raise RuntimeError(f"the fake server did not start: {line!r}")
    return FakeProcess(proc, int(line))
