"""The transport benchmark runs end to end and prints the machine-readable shape (contract)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow


def test_json_output_has_the_contract_shape() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "bench.transport", "--json", "--seconds", "0.3", "--sizes", "1228800",
         "--modes", "30hz"], capture_output=True, text=True, timeout=120, check=True)
    doc = json.loads(out.stdout)
    assert doc["bench"] == "transport"
    names = {r["name"] for r in doc["results"]}
    assert names == {"memcpy", "slot.read", "slot.borrow", "ring", "mp.queue", "mp.pipe", "zmq"}
    for r in doc["results"]:
        assert r["bytes"] == 1228800 and r["mode"] == "30hz"
        assert r["torn"] == 0, r
        assert r["messages"] > 0 and r["p50_us"] > 0 and r["p99_us"] >= r["p50_us"], r
    assert doc["ratios"][0]["zmq_over_borrow"] > 0


def test_bad_arguments_get_one_line_error() -> None:
    out = subprocess.run([sys.executable, "-m", "bench.transport", "--modes", "60hz"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "--modes" in out.stderr
