"""The CLI verbs against a live supervisor: status --json, swap errors, stop, profile."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.pipeline.graphs import toy_chain
from tests.pipeline.harness import Pipeline, processes_mentioning


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True, timeout=120)


def test_status_swap_stop_profile(tmp_path: Path) -> None:
    p = Pipeline(tmp_path, toy_chain(work_ms=5), duration=None)
    try:
        p.wait_running()
        out = cli("status", str(p.run_dir), "--json")
        assert out.returncode == 0, out.stderr
        doc = json.loads(out.stdout)
        assert doc["run"] == str(p.run_dir)
        assert set(doc["stages"]) == {"camera", "relay", "detector"}
        for s in doc["stages"].values():
            assert {"pid", "state", "impl", "restarts", "achieved_hz"} <= set(s)
            assert s["state"] == "running"
        out = cli("status", str(p.run_dir))
        assert out.returncode == 0 and "relay" in out.stdout
        bad = cli("swap", str(p.run_dir), "relay", "stages.toy:Nope")
        assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "has no 'Nope'" in bad.stderr
        bad = cli("swap", str(p.run_dir), "nosuch", "stages.toy:PassThrough")
        assert bad.returncode == 2 and "no stage 'nosuch'" in bad.stderr
        ok = cli("swap", str(p.run_dir), "relay", "stages.toy:TaggedPassThrough")
        assert ok.returncode == 0 and "output gap" in ok.stdout, ok.stderr
        assert cli("stop", str(p.run_dir)).returncode == 0
        assert p.wait_exit() == 0
        out = cli("profile", str(p.run_dir))
        assert out.returncode == 0, out.stderr
        assert "budget misses" in out.stdout
        assert (p.run_dir / "timeline.png").stat().st_size > 1000
        assert (p.run_dir / "blind_gaps.png").stat().st_size > 1000
        trace = json.loads((p.run_dir / "trace.json").read_text())
        assert any(e.get("ph") == "X" and e["name"] == "relay" for e in trace["traceEvents"])
        prof = json.loads((p.run_dir / "profile.json").read_text())
        for s in prof["stages"].values():
            assert {"target_hz", "achieved_hz", "latency_ms", "budget_misses", "missed_ticks", "drops",
                    "restarts", "blind_gap_ms"} <= set(s)
            assert set(s["latency_ms"]) == {"p50", "p95", "p99", "max"}
            assert set(s["blind_gap_ms"]) == {"p50", "p95", "max"}
    finally:
        p.kill()
    assert processes_mentioning(str(p.run_dir)) == []
    gone = cli("status", str(p.run_dir))
    assert gone.returncode == 2 and "no supervisor is running" in gone.stderr
