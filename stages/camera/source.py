"""An OpenCV camera source: a `cv2.VideoCapture` drained by its own thread, newest frame first.

A source is a device index (`0`, or a string of digits), a video file, or a stream URL
(`rtsp://`, `rtsps://`, `http://`, `https://`). A live source (a device, a stream) is read as fast as
it delivers: a camera must be drained at its own rate or its driver's buffer serves stale frames. A
file plays at its own fps (or the one asked for), from its start, once or in a loop. Each frame is
converted BGR -> RGB and resized to the asked size (INTER_AREA) on that thread; `take()` hands out
the newest one not taken yet and never waits. A frame read but superseded before anyone took it is
counted as dropped.
"""

from __future__ import annotations

import logging
import os
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from pipeline.errors import UserError

SourceSpec = int | str
Kind = Literal["device", "file", "stream"]
STREAM_SCHEMES = ("rtsp", "rtsps", "http", "https")
RETRY_S = 0.05  # a live source whose read failed is opened again after this
DESCRIPTION_MAX = 120  # characters of a description: it travels in every frame (FrameMeta.source, max_length)


class SourceError(UserError):
    """The source cannot be opened: its text is one line, without the param's path."""


def parse_source(value: SourceSpec) -> SourceSpec:
    """A device index (an int, or a string of digits), else the path or URL as given."""
    if isinstance(value, bool):
        raise ValueError("expected a device index, a file or a URL, not a boolean")
    if isinstance(value, int):
        if value < 0:
            raise ValueError(f"device index {value}: expected 0 or more")
        return value
    text = value.strip()
    if not text:
        raise ValueError("empty: expected a device index, a file or a URL")
    return int(text) if text.isdigit() else text


def kind_of(source: SourceSpec) -> Kind:
    if isinstance(source, int):
        return "device"
    scheme = source.split("://", 1)[0].lower() if "://" in source else ""
    return "stream" if scheme in STREAM_SCHEMES else "file"


def describe(source: SourceSpec) -> str:
    """What a log line or a frame's meta calls the source (a URL's password left out)."""
    kind = kind_of(source)
    if kind == "device":
        text = f"device {source}"
    elif kind == "stream":
        text = "stream " + re.sub(r"://([^/@:]*):[^/@]*@", r"://\1:***@", str(source))
    else:
        text = f"file {source}"
    return text if len(text) <= DESCRIPTION_MAX else text[: DESCRIPTION_MAX - 3] + "..."


def check_source(source: SourceSpec) -> None:
    """Raise ValueError for what is wrong before opening anything (a file that does not exist)."""
    if kind_of(source) == "file" and not Path(source).is_file():
        raise ValueError(f"no such file: {source}" if not Path(source).exists() else f"not a file: {source}")


def quiet_backends() -> None:
    """Silence OpenCV's and FFMPEG's own log lines (a line per failed open or read timeout) for this
    process: the source reports its failures itself, once. Takes effect before FFMPEG's first use."""
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET


def to_rgb(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """A captured image (BGR, or grey, or BGRA) as RGB uint8 of height x width."""
    if image.shape[1] != width or image.shape[0] != height:
        image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
    return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB if image.shape[2] == 4 else cv2.COLOR_BGR2RGB)


@dataclass(frozen=True)
class Frame:
    rgb: np.ndarray  # height x width x 3, RGB
    index: int  # frames read from the source before this one (a looping file keeps counting)
    stamp_s: float  # a file: its position in the file, s (CAP_PROP_POS_MSEC); live: CLOCK_MONOTONIC at read
    loop: int  # a file: how many times it started again before this frame
    dropped: int  # frames read but never taken, up to this one


def _open_within(opener: Callable[[], cv2.VideoCapture], timeout_s: float, what: str) -> cv2.VideoCapture:
    """Open on a helper thread, so that a backend ignoring its timeout cannot hang setup."""
    box: list[cv2.VideoCapture | BaseException] = []
    lock = threading.Lock()
    gave_up = threading.Event()

    def run() -> None:
        try:
            result: cv2.VideoCapture | BaseException = opener()
        except BaseException as exc:  # handed to the caller's thread
            result = exc
        with lock:
            if gave_up.is_set():  # too late: nobody will use it, so it holds no device
                if not isinstance(result, BaseException):
                    result.release()
                return
            box.append(result)

    t = threading.Thread(target=run, name="camera-open", daemon=True)
    t.start()
    t.join(timeout_s)
    with lock:
        if not box:
            gave_up.set()
    if gave_up.is_set():
        raise SourceError(f"{what} did not answer within {timeout_s:g} s (open_timeout_s)")
    if isinstance(box[0], BaseException):
        raise SourceError(f"{what} does not open: {box[0]}")
    return box[0]


def open_capture(source: SourceSpec, timeout_s: float, fps: float | None = None,
                 size: tuple[int, int] | None = None, read_timeout_s: float | None = None) -> cv2.VideoCapture:
    """A `cv2.VideoCapture` that has opened, or SourceError. A stream's reads wait at most
    `read_timeout_s` (default: `timeout_s`); a device is asked for `fps` and `size` (width, height),
    and may choose another mode."""
    kind = kind_of(source)
    what = describe(source)
    if kind == "file":
        try:
            check_source(source)
        except ValueError as exc:
            raise SourceError(str(exc)) from None
        cap = _open_within(lambda: cv2.VideoCapture(str(source)), timeout_s, what)
    elif kind == "stream":  # FFMPEG honours these timeouts for network sources
        params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, int(timeout_s * 1000),
                  cv2.CAP_PROP_READ_TIMEOUT_MSEC, int((read_timeout_s or timeout_s) * 1000)]
        cap = _open_within(lambda: cv2.VideoCapture(str(source), cv2.CAP_FFMPEG, params), timeout_s + 1.0, what)
    else:
        cap = _open_within(lambda: cv2.VideoCapture(int(source)), timeout_s, what)
    if not cap.isOpened():
        cap.release()
        hint = {"file": " (not a video OpenCV can read)", "device": f" (is there a camera at /dev/video{source}?)",
                "stream": f" (nothing answered within {timeout_s:g} s, or not a stream OpenCV can read)"}[kind]
        raise SourceError(f"{what} does not open{hint}")
    if kind == "device":
        if fps is not None:
            cap.set(cv2.CAP_PROP_FPS, fps)
        if size is not None:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, size[0])
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, size[1])
    return cap


class CameraSource:
    """One opened source and the thread that reads it; `start()` begins reading (a file's playback).

    A live source whose read fails (a stream silent for `read_timeout_s`, a device gone) is opened
    again, and again, until frames come back; the first failure is logged, every one is counted.
    """

    def __init__(self, source: SourceSpec, width: int, height: int, *, fps: float | None = None, loop: bool = False,
                 open_timeout_s: float = 5.0, read_timeout_s: float = 5.0, log: logging.Logger | None = None):
        self.source = parse_source(source)
        self.kind = kind_of(self.source)
        self.description = describe(self.source)
        self.width, self.height = width, height
        self.loop = loop
        self.log = log or logging.getLogger("rtnav.camera")
        self.open_timeout_s, self.read_timeout_s = open_timeout_s, read_timeout_s
        self._fps = fps
        self.cap = self._open()
        reported = self.cap.get(cv2.CAP_PROP_FPS)
        self.source_fps = float(reported) if reported and np.isfinite(reported) and 0 < reported < 1000 else None
        # A file plays at `fps`, else its own rate, else 30; a live source delivers at its own.
        self.play_fps = (fps or self.source_fps or 30.0) if self.kind == "file" else None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._newest: Frame | None = None
        self.read = 0  # frames read
        self.taken = 0  # frames handed out by take()
        self.dropped = 0  # frames read and superseded before anyone took them
        self.failures = 0  # failed reads (and failed reopenings) of a live source
        self.loops = 0
        self.ended = False  # a file reached its end (not looping): nothing more will come
        self.error: str | None = None  # why the reading thread stopped, if it failed
        self.started_at: float | None = None
        self.last_frame_at: float | None = None

    # ---- the consumer's side ---------------------------------------------------------------------
    def start(self) -> None:
        if self._thread is None:
            self.started_at = time.monotonic()
            self._thread = threading.Thread(target=self._run, name="camera-read", daemon=True)
            self._thread.start()

    def take(self) -> Frame | None:
        """The newest frame not taken yet (None: none new); never waits on the source."""
        with self._lock:
            frame, self._newest = self._newest, None
            if frame is not None:
                self.taken += 1
            return frame

    def exhausted(self) -> bool:
        """The file has ended and its last frame has been taken."""
        with self._lock:
            return self.ended and self._newest is None

    def silent_for(self) -> float:
        """Seconds since the last frame arrived (since `start()` before the first); 0 before start."""
        last = self.last_frame_at or self.started_at
        return 0.0 if last is None else time.monotonic() - last

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(max(self.open_timeout_s, self.read_timeout_s) + 2.0)
            if self._thread.is_alive():  # stuck in a backend's read: releasing under it could crash
                self.log.warning("%s: the reading thread did not stop; the capture is left open", self.description)
                return
        self.cap.release()

    # ---- the reading thread ----------------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._read_all()
        except Exception as exc:  # the consumer's next take() must not wait for the stall to find out
            self.error = f"{type(exc).__name__}: {exc}"
            self.log.exception("%s: the reading thread failed", self.description)

    def _read_all(self) -> None:
        period = 1.0 / self.play_fps if self.play_fps else 0.0
        due = time.monotonic()
        in_pass = 0  # frames read since the file (re)started
        while not self._stop.is_set():
            if period and self._stop.wait(max(0.0, due - time.monotonic())):
                break
            ok, image = self.cap.read()
            now = time.monotonic()
            if not ok or image is None:
                if self.kind != "file":
                    self._failed()
                    continue
                if self.loop and in_pass > 0 and self._rewind():
                    self.loops += 1
                    in_pass = 0
                    continue
                with self._lock:
                    self.ended = True
                return
            stamp = self.cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0 if self.kind == "file" else now
            rgb = to_rgb(image, self.width, self.height)
            with self._lock:
                if self._newest is not None:
                    self.dropped += 1
                self._newest = Frame(rgb, self.read, stamp, self.loops, self.dropped)
                self.read += 1
                self.last_frame_at = now
            in_pass += 1
            due = max(due + period, now) if period else now  # late: go on from now, never burst

    def _open(self) -> cv2.VideoCapture:
        return open_capture(self.source, self.open_timeout_s, self._fps if self.kind == "device" else None,
                            (self.width, self.height), self.read_timeout_s)

    def _failed(self) -> None:
        """A live source's read failed: count it, say so the first time, and open the source again
        (FFMPEG's capture stays failed after a timeout)."""
        self.failures += 1
        if self.failures == 1:
            self.log.warning("%s stopped delivering frames; opening it again until it does (further failures "
                             "are counted, not logged)", self.description)
        if self._stop.wait(RETRY_S):
            return
        self.cap.release()
        try:
            self.cap = self._open()
        except SourceError:
            self.failures += 1
            self.cap = cv2.VideoCapture()  # not opened: its reads fail at once, and the next one retries

    def _rewind(self) -> bool:
        """Back to the file's first frame: by seeking, or by opening it again where it cannot seek."""
        if self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0):
            return True
        self.cap.release()
        self.cap = cv2.VideoCapture(str(self.source))
        return self.cap.isOpened()
