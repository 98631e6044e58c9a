"""The pipeline benchmark runs end to end and prints the contract shape."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow


def test_json_output_has_the_contract_shape() -> None:
    out = subprocess.run([sys.executable, "-m", "bench.pipeline", "--json", "--seconds", "3"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    doc = json.loads(out.stdout)
    assert doc["bench"] == "pipeline"
    by = {r["name"]: r for r in doc["results"]}
    assert set(by) == {"rtnav", "mp.queue"}
    for r in by.values():
        assert r["frames"] > 30 and r["p50_ms"] > 0 and r["p99_ms"] >= r["p50_ms"]
        assert isinstance(r["missed_ticks"], int)
    assert 0 < by["rtnav"]["supervisor_cpu_pct"] < 100
    assert by["rtnav"]["swap"]["ok"] and by["rtnav"]["swap"]["gap_ms"] > 0
