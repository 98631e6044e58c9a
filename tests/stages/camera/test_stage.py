"""The camera stage through `Stage.for_test`: the newest frame, drops counted, the end of a file."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from pydantic import ValidationError

from pipeline.errors import UserError
from pipeline.impl import ImplError, validate_params
from pipeline.stage import Out
from stages.camera.stage import CameraStage
from stages.common import messages as m
from tests.stages.camera.video import bottom_pixel, index_of, write_video


@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_video(tmp_path_factory.mktemp("camera") / "clip.avi", frames=40, fps=20)


def step_until(stage: CameraStage, timeout_s: float = 10.0) -> Out | None:
    """Step as a fast timer would until a frame goes out (or the stage asks to finish)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and stage.ctx.finished is None:
        out = stage.step({})
        if out is not None:
            return out["frames"]
        time.sleep(0.002)
    return None


def test_the_params_bind_the_frame_size(video: Path) -> None:
    stage = CameraStage.for_test({"source": str(video), "width": 80, "height": 60})
    try:
        (spec,) = stage.ctx.writes["frames"].arrays
        assert (spec.name, spec.shape) == ("rgb", (60, 80, 3))
        assert stage.ctx.dims == {"H": 60, "W": 80}
    finally:
        stage.teardown()


def test_it_publishes_the_newest_frame_and_counts_the_drops(video: Path) -> None:
    stage = CameraStage.for_test({"source": str(video), "width": 80, "height": 60, "fps": 100})
    try:
        first = step_until(stage)
        time.sleep(0.2)  # a slow timer: ~20 frames arrive before the next step
        newest = step_until(stage)
    finally:
        stage.teardown()
    for out in (first, newest):
        meta = m.FrameMeta.model_validate(out.meta.model_dump())
        assert out.arrays["rgb"].shape == (60, 80, 3)
        assert index_of(out.arrays["rgb"]) == meta.index
        assert bottom_pixel(out.arrays["rgb"])[2] > 240  # RGB: the blue half is blue
        assert out.frame_id == meta.index and out.sim_time == meta.stamp_s == pytest.approx(meta.index / 20.0)
        assert meta.source == f"file {video}"
    assert newest.meta.index >= first.meta.index + 5, (first.meta, newest.meta)
    assert newest.meta.dropped == newest.meta.index - 1  # everything read between the two steps
    assert stage.ctx.results["fields"]["camera_frames_dropped"] >= newest.meta.dropped


def test_the_end_of_a_file_ends_the_run(video: Path) -> None:
    stage = CameraStage.for_test({"source": str(video), "width": 80, "height": 60, "fps": 200})
    published = []
    try:
        while (out := step_until(stage)) is not None:
            published.append(out.meta.index)
    finally:
        stage.teardown()
    assert stage.ctx.finished == f"end of file {video} (40 frames)"
    fields = stage.ctx.results["fields"]
    assert fields["camera_frames_read"] == 40 and fields["camera_frames_published"] == len(published)
    assert len(published) + fields["camera_frames_dropped"] == 40
    assert published == sorted(published) and published[-1] == 39  # the last frame goes out before the end


def test_a_looping_file_does_not_end(video: Path) -> None:
    stage = CameraStage.for_test({"source": str(video), "width": 80, "height": 60, "fps": 400, "loop": True})
    try:
        end = time.monotonic() + 10
        out = None
        while time.monotonic() < end and (out is None or out.meta.loop < 1):
            out = step_until(stage) or out
    finally:
        stage.teardown()
    assert stage.ctx.finished is None
    assert out is not None and out.meta.loop >= 1 and out.meta.index >= 40


@pytest.mark.parametrize("params, path, message", [
    ({"source": "no/such.mp4"}, "source", "no such file: no/such.mp4"),
    ({"source": 1.5}, "source", "expected a device index, a file or a URL"),
    ({"source": "rtsp://cam/live", "fps": 15}, "fps", "a stream plays at its sender's rate"),
    ({"source": 0, "width": 4}, "width", "greater than or equal to 8"),
])
def test_param_mistakes_name_the_param(params, path, message) -> None:
    with pytest.raises(ImplError, match=message) as exc:
        validate_params(CameraStage, params)
    assert exc.value.subpath == path and "\n" not in str(exc.value)
    with pytest.raises(ValidationError):
        CameraStage.for_test(params)


def test_a_stall_shorter_than_a_frame_is_refused_at_setup(video: Path) -> None:
    with pytest.raises(UserError) as exc:
        CameraStage.for_test({"source": str(video), "fps": 0.5, "stall_s": 1.0}, name="camera")
    assert str(exc.value) == f"stages.camera.params.stall_s: 1 s is no longer than a frame of file {video} at 0.5 fps"


def test_a_device_that_does_not_open_is_a_one_line_error_at_setup() -> None:
    with pytest.raises(UserError) as exc:
        CameraStage.for_test({"source": "97", "open_timeout_s": 2}, name="camera")
    assert str(exc.value) == ("stages.camera.params.source: device 97 does not open "
                              "(is there a camera at /dev/video97?)")
