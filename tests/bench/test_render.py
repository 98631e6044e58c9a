"""The render benchmark runs and prints the contract shape, flat and lit side by side."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow


def test_json_output_has_the_contract_shape() -> None:
    out = subprocess.run([sys.executable, "-m", "bench.render", "--json", "--frames", "3", "--no-build"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    doc = json.loads(out.stdout)
    assert doc["bench"] == "render" and doc["scene_build_s"] > 0 and doc["bake_s"] > 0
    frames = [r for r in doc["results"] if "fps" in r]
    cases = {(r["width"], r["height"], r["threads"], r["outputs"], r["shading"]) for r in frames}
    assert len(cases) == 24 and all(r["fps"] > 0 for r in frames)
    names = {r["name"] for r in frames}
    assert "320x240.2t.rgbd+masks" in names and "320x240.2t.rgbd+masks.lit" in names  # flat keeps its old names
    lit = [r for r in frames if r["shading"] == "lit"]
    assert all(r["p50_vs_flat"] > 0 for r in lit)
