"""The render benchmark runs and prints the contract shape."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow


def test_json_output_has_the_contract_shape() -> None:
    out = subprocess.run([sys.executable, "-m", "bench.render", "--json", "--frames", "3"], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    doc = json.loads(out.stdout)
    assert doc["bench"] == "render" and doc["scene_build_s"] > 0
    cases = {(r["width"], r["height"], r["threads"], r["outputs"]) for r in doc["results"]}
    assert len(cases) == 12 and all(r["fps"] > 0 for r in doc["results"])
