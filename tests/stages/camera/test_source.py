"""The camera library on a video file the test writes: order, colours, size, stamps, pace, loops, errors."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from stages.camera.source import CameraSource, Frame, SourceError, describe, kind_of, parse_source, to_rgb
from tests.stages.camera.video import bottom_pixel, frame_image, index_of, write_video


@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_video(tmp_path_factory.mktemp("camera") / "clip.avi", frames=40, fps=20)


def drain(src: CameraSource, timeout_s: float = 20.0, until: int | None = None) -> list[Frame]:
    """Take frames as a fast consumer would, until the file is done (or `until` frames were read)."""
    src.start()
    frames: list[Frame] = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not src.exhausted() and (until is None or src.read < until):
        f = src.take()
        if f is not None:
            frames.append(f)
        time.sleep(0.001)
    f = src.take()
    frames += [f] if f is not None else []
    return frames


@pytest.mark.parametrize("value, parsed, kind, text", [
    (0, 0, "device", "device 0"),
    ("2", 2, "device", "device 2"),
    (" 3 ", 3, "device", "device 3"),
    ("clip.mp4", "clip.mp4", "file", "file clip.mp4"),
    ("rtsp://cam.local:8554/live", "rtsp://cam.local:8554/live", "stream", "stream rtsp://cam.local:8554/live"),
    ("rtsp://admin:secret@10.0.0.5/h264", "rtsp://admin:secret@10.0.0.5/h264", "stream",
     "stream rtsp://admin:***@10.0.0.5/h264"),
    ("HTTP://host/video.mjpg", "HTTP://host/video.mjpg", "stream", "stream HTTP://host/video.mjpg"),
])
def test_a_source_is_a_device_a_file_or_a_stream(value, parsed, kind, text) -> None:
    assert parse_source(value) == parsed
    assert kind_of(parsed) == kind
    assert describe(parsed) == text


@pytest.mark.parametrize("value, message", [(-1, "device index -1: expected 0 or more"), ("", "empty"),
                                            (True, "not a boolean")])
def test_a_source_that_is_no_source_is_refused(value, message) -> None:
    with pytest.raises(ValueError, match=message):
        parse_source(value)


def test_to_rgb_swaps_blue_and_red_and_resizes() -> None:
    rgb = to_rgb(frame_image(5, 160, 120), 80, 60)
    assert rgb.shape == (60, 80, 3) and rgb.dtype == np.uint8
    assert bottom_pixel(rgb) == (0, 0, 255)
    assert index_of(rgb) == 5


def test_a_file_is_read_in_order_as_rgb_at_the_asked_size_with_its_own_stamps(video: Path) -> None:
    src = CameraSource(str(video), 80, 60, fps=200)
    try:
        frames = drain(src)
    finally:
        src.close()
    assert src.ended and src.read == 40 and src.loops == 0
    assert len(frames) + src.dropped == 40 and len(frames) >= 20, (len(frames), src.dropped)
    indices = [f.index for f in frames]
    assert indices == sorted(set(indices))
    for f in frames:
        assert f.rgb.shape == (60, 80, 3) and f.rgb.dtype == np.uint8
        assert index_of(f.rgb) == f.index  # the frame the file holds at that index
        r, g, b = bottom_pixel(f.rgb)
        assert b > 240 and r < 15 and g < 15, (r, g, b)  # blue stays blue: BGR -> RGB
        assert f.stamp_s == pytest.approx(f.index / 20.0, abs=1e-6)  # the file's time, not the wall clock's
    # frames dropped so far = frames read before this one that were not taken
    assert all(f.dropped == f.index - i for i, f in enumerate(frames))


def test_a_file_plays_at_its_own_fps(tmp_path: Path) -> None:
    clip = write_video(tmp_path / "short.avi", frames=10, fps=20)
    src = CameraSource(str(clip), 160, 120)
    arrivals = []
    try:
        src.start()
        end = time.monotonic() + 10
        while not src.exhausted() and time.monotonic() < end:
            if src.take() is not None:
                arrivals.append(time.monotonic())
            time.sleep(0.001)
    finally:
        src.close()
    assert src.play_fps == 20.0 and src.read == 10
    span = arrivals[-1] - arrivals[0]
    assert 0.40 <= span <= 0.9, span  # 9 periods of 50 ms (and the first frame is not late)


def test_a_looping_file_starts_again_and_keeps_counting(video: Path) -> None:
    src = CameraSource(str(video), 80, 60, fps=400, loop=True)
    try:
        frames = drain(src, until=100)
    finally:
        src.close()
    assert not src.ended and src.loops >= 2
    later = [f for f in frames if f.loop > 0]
    assert later and all(f.index >= 40 * f.loop for f in later)
    for f in later:  # the index keeps counting; the picture and the stamp are the file's
        assert index_of(f.rgb) == f.index - 40 * f.loop
        assert f.stamp_s == pytest.approx((f.index - 40 * f.loop) / 20.0, abs=1e-6)


def test_what_does_not_open_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match=r"^no such file: .*nope\.avi$"):
        CameraSource(str(tmp_path / "nope.avi"), 80, 60)
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"this is no video" * 100)
    with pytest.raises(SourceError, match=r"^file .*junk\.avi does not open \(not a video OpenCV can read\)$"):
        CameraSource(str(junk), 80, 60)
    with pytest.raises(SourceError, match=r"^device 97 does not open \(is there a camera at /dev/video97\?\)$"):
        CameraSource(97, 80, 60, open_timeout_s=2)
