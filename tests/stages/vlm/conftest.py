"""The real model for the VLM tests: the Gemma GGUF the install step assembled, and a real
OpenAI-compatible server (`python -m llama_cpp.server`) on 127.0.0.1, started and stopped here."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from stages.vlm.backends.local import LocalConfig, model_path

MODEL_ALIAS = "gemma3-270m"


@pytest.fixture(scope="session")
def gguf() -> Path:
    try:
        return model_path(LocalConfig())
    except ValueError as exc:  # the install step did not run: say so instead of failing obscurely
        pytest.fail(str(exc))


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


@pytest.fixture(scope="module")
def llama_server(gguf: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    server = start_server(gguf, tmp_path_factory.mktemp("llama_server") / "server.log")
    yield server
    server.stop()
