"""Requests, clocks and a real OpenAI-compatible server for the VLM tests (shared by the test modules
and conftest.py, which none of them imports)."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import time
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from pipeline.stage import Received, received
from stages.common import messages as m
from stages.vlm.queue import Pending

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
