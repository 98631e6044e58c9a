"""The camera on a stream URL, in a network namespace with only loopback (no packet leaves the host):
a server that never answers (the open times out), one that stops sending (the stage fails)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).parents[3]


def run_case(case: str) -> dict:
    cmd = f"ip link set lo up && exec {sys.executable} -m tests.stages.camera.streams {case}"
    r = subprocess.run(["unshare", "--net", "sh", "-c", cmd], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.splitlines()[-1])


def test_a_url_that_does_not_answer_is_one_line_at_setup() -> None:
    got = run_case("silent")
    assert got["error"] is not None, got
    assert got["error"].startswith(f"stages.camera.params.source: stream {got['url']} ")
    assert "does not open" in got["error"] or "did not answer within 1 s" in got["error"]
    assert "\n" not in got["error"] and got["seconds"] < 4.0, got


def test_a_stream_that_stops_is_logged_once_counted_and_fails_the_stage_after_stall_s() -> None:
    got = run_case("stall")
    frames = got["frames"]
    assert frames and len(frames) + got["results"]["camera_frames_dropped"] == 20, got
    assert all(f["picture"] == f["index"] for f in frames)  # in order, RGB as sent
    assert all(f["stamp_s"] >= got["started_at"] for f in frames)  # a live source: CLOCK_MONOTONIC at read
    assert got["error"].startswith(f"stream {got['url']}: no frame for 1 s after 20 frames ("), got
    assert got["failures"] >= 1 and got["silent_s"] >= 1.0, got  # the read timed out, and it was opened again
    stopped = [w for w in got["warnings"] if "stopped delivering" in w]
    assert len(stopped) == 1, got["warnings"]
