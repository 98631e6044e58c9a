"""The real model for the VLM tests: the Gemma GGUF the install step assembled, and a real
OpenAI-compatible server (`python -m llama_cpp.server`) on 127.0.0.1, started and stopped here
(helpers.start_server)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from stages.vlm.backends.local import LocalConfig, model_path
from tests.stages.vlm.helpers import Server, start_server


@pytest.fixture(scope="session")
def gguf() -> Path:
    try:
        return model_path(LocalConfig())
    except ValueError as exc:  # the install step did not run: say so instead of failing obscurely
        pytest.fail(str(exc))


@pytest.fixture(scope="module")
def llama_server(gguf: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    server = start_server(gguf, tmp_path_factory.mktemp("llama_server") / "server.log")
    yield server
    server.stop()
