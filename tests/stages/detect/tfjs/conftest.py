"""The runner tests run on one torch thread, against the stored TF.js fixtures."""

from __future__ import annotations

import pytest
import torch

from pipeline.errors import UserError
from tools.reference_check import load_fixtures


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Deterministic numerics, and no oversubscription stalls when other processes hold a core."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def fixtures() -> dict:
    try:
        return {f.name: f for f in load_fixtures()}
    except UserError as exc:  # the fixtures are in the repo; the model comes from the install step
        pytest.fail(str(exc))
