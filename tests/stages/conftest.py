"""Simulator tests use the furniture catalogue the install step builds (`make assets`)."""

from __future__ import annotations

import pytest

from pipeline.errors import UserError
from stages.sim.assets.catalogue import Model, load_catalogue


@pytest.fixture(scope="session")
def catalogue() -> list[Model]:
    try:
        return load_catalogue()
    except UserError as exc:  # the install step did not run: say so instead of failing obscurely
        pytest.fail(str(exc))
