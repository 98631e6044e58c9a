"""profiles/camera.yaml on a video file the test writes, checked and run by the real CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.graph import load_doc
from tests.pipeline.harness import Pipeline, processes_mentioning
from tests.stages.camera.video import write_video

PROFILE = Path(__file__).parents[3] / "profiles" / "camera.yaml"


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True, timeout=60)


def test_the_profile_checks() -> None:
    r = cli("check", str(PROFILE))
    assert r.returncode == 0, r.stderr


def test_a_missing_file_is_one_line_at_check(tmp_path: Path) -> None:
    missing = tmp_path / "nope.mp4"
    r = cli("check", str(PROFILE), "--set", f"stages.camera.params.source={missing}")
    assert r.returncode == 2
    assert r.stderr == f"error: {PROFILE}: stages.camera.params.source: no such file: {missing}\n"


@pytest.mark.slow
def test_the_profile_plays_a_file_to_its_end_under_the_supervisor(tmp_path: Path) -> None:
    clip = write_video(tmp_path / "clip.avi", frames=40, fps=20)
    p = Pipeline(tmp_path, load_doc(PROFILE), duration=20,
                 extra=["--set", f"stages.camera.params.source={clip}"])
    try:
        assert p.wait_exit(timeout=60) == 0, p.output
    finally:
        p.kill()
    assert processes_mentioning(str(p.run_dir)) == []
    summary = json.loads((p.run_dir / "summary.json").read_text())
    assert summary["stop_reason"] == f"stage camera finished: end of file {clip} (40 frames)", summary
    assert summary["camera_frames_read"] == 40 and summary["camera_fps"] == 20.0
    published = summary["camera_frames_published"]
    assert published + summary["camera_frames_dropped"] == 40
    assert summary["preview_frames"] + summary["preview_missed"] == 40 and summary["preview_last_index"] == 39
    preview = p.profile()["stages"]["preview"]  # the consumer steps once per frame: the camera's rate
    assert preview["steps"] == summary["preview_frames"] >= 30, (preview, summary)
    assert 15.0 <= preview["achieved_hz"] <= 21.0, preview
    assert 40.0 <= preview["blind_gap_ms"]["p50"] <= 60.0, preview
    assert (p.run_dir / "preview.png").is_file()
    assert "frames read" in p.output and "preview" in p.output


@pytest.mark.slow
def test_a_device_that_does_not_open_ends_the_run_with_one_line(tmp_path: Path) -> None:
    p = Pipeline(tmp_path, load_doc(PROFILE), duration=20,
                 extra=["--set", "stages.camera.params.source=97", "--set", "stages.camera.params.open_timeout_s=2"])
    try:
        assert p.wait_exit(timeout=60) == 2, p.output
    finally:
        p.kill()
    assert processes_mentioning(str(p.run_dir)) == []
    assert p.output.splitlines()[-1] == ("error: stages.camera.params.source: device 97 does not open "
                                         "(is there a camera at /dev/video97?)")
