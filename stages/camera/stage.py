"""The camera stage: an OpenCV source (a device, a video file, a stream URL) publishing RGB frames.

A timer stage: each step takes the newest frame the source's reading thread has
(`stages.camera.source.CameraSource`) and publishes it on `frames`, or nothing if none arrived
since; it never waits on the source, so its timer should run faster than the source (a frame
superseded before a step took it is dropped, and counted). A file ends the run at its end unless
it loops; a source silent for `stall_s` fails the stage, so the graph's restart policy decides what
happens next (a restart opens it anew).
"""

from __future__ import annotations

import time

from pydantic import BaseModel, Field, ValidationInfo, field_validator
from pydantic_core import PydanticCustomError

from pipeline.errors import UserError
from pipeline.stage import Column, Inputs, Out, Outputs, Stage, StageContext, StageParams
from stages.camera import source as cam
from stages.common import messages as m

RESULTS_EVERY_S = 1.0
COLUMNS = [Column("camera_frames_read", "frames read", "d"), Column("camera_frames_published", "published", "d"),
           Column("camera_frames_dropped", "dropped", "d"), Column("camera_read_failures", "failed reads", "d")]


class CameraParams(StageParams):
    source: cam.SourceSpec = 0  # a device index (0, or "0"), a video file, or an rtsp:// or http(s):// URL
    width: int = Field(default=640, ge=8, le=8192)  # what is published (resized with INTER_AREA)
    height: int = Field(default=480, ge=8, le=8192)
    fps: float | None = Field(default=None, gt=0, le=1000)  # a file: play at this rate (default: its own);
    # a device: ask it for this rate; a stream plays at its sender's rate
    loop: bool = False  # a file: start again at its end (else the run ends there)
    open_timeout_s: float = Field(default=5.0, gt=0)  # a source not open within this is an error at setup
    stall_s: float = Field(default=5.0, gt=0)  # no frame for this long: the stage fails

    @field_validator("source", mode="before")  # before: pydantic would take `true` for device 1
    @classmethod
    def _source(cls, value: object) -> cam.SourceSpec:
        if not isinstance(value, int | str):
            raise PydanticCustomError("camera_source", "expected a device index, a file or a URL")
        try:
            source = cam.parse_source(value)
            cam.check_source(source)  # a file that does not exist is refused at graph check
        except ValueError as exc:  # the message as it is (pydantic's would start "Value error, ")
            raise PydanticCustomError("camera_source", str(exc)) from None
        return source

    @field_validator("fps")
    @classmethod
    def _fps(cls, value: float | None, info: ValidationInfo) -> float | None:
        if value is not None and cam.kind_of(info.data.get("source", 0)) == "stream":
            raise PydanticCustomError("camera_fps", "a stream plays at its sender's rate; fps applies to a file "
                                                    "or a device")
        return value


class CameraStage(Stage):
    """Writes `frames` (RGB, height x width) as the source delivers them."""

    Params = CameraParams
    wall_clock_only = "a camera delivers frames on the wall clock"
    writes = {"frames": m.FRAMES}

    @classmethod
    def dims(cls, params: BaseModel) -> dict[str, int]:
        return {"H": params.height, "W": params.width}

    def setup(self, ctx: StageContext) -> None:
        p: CameraParams = ctx.params
        cam.quiet_backends()  # this process is the stage's: its source's failures are logged here, once
        try:
            # A stream's read waits half of stall_s, so it is opened again once before the stage gives up.
            self.source = cam.CameraSource(p.source, p.width, p.height, fps=p.fps, loop=p.loop,
                                           open_timeout_s=p.open_timeout_s, read_timeout_s=p.stall_s / 2, log=ctx.log)
        except cam.SourceError as exc:
            raise UserError(f"stages.{ctx.name}.params.source: {exc}") from None
        if self.source.play_fps and 1.0 / self.source.play_fps >= p.stall_s:
            self.source.close()
            raise UserError(f"stages.{ctx.name}.params.stall_s: {p.stall_s:g} s is no longer than a frame of "
                            f"{self.source.description} at {self.source.play_fps:g} fps")
        rate = self.source.play_fps or self.source.source_fps
        ctx.log.info("%s open: %s fps%s", self.source.description, f"{rate:g}" if rate else "unknown",
                     ", looping" if p.loop and self.source.kind == "file" else "")
        if rate and ctx.rate_hz is not None and ctx.rate_hz < rate:
            ctx.log.warning("the stage's timer (%g Hz) is slower than the source (%g fps): frames will be dropped",
                            ctx.rate_hz, rate)
        self._results_at = 0.0

    def step(self, inputs: Inputs) -> Outputs | None:
        src = self.source
        src.start()  # the first step: a file plays from here, not from setup
        if src.error is not None:
            raise RuntimeError(f"{src.description}: reading failed: {src.error}")
        frame = src.take()
        if frame is None:
            if src.exhausted():
                self._write_results()
                self.ctx.finish(f"end of {src.description} ({src.read} frames)")
            elif src.silent_for() > self.ctx.params.stall_s:
                self._write_results()
                raise RuntimeError(f"{src.description}: no frame for {self.ctx.params.stall_s:g} s after "
                                   f"{src.read} frames ({src.failures} failed reads or reopenings)")
            self._maybe_results()
            return None
        self._maybe_results()
        meta = m.FrameMeta(index=frame.index, stamp_s=frame.stamp_s, loop=frame.loop, dropped=frame.dropped,
                           source=src.description)
        return {"frames": Out({"rgb": frame.rgb}, meta, sim_time=frame.stamp_s, frame_id=frame.index)}

    def _maybe_results(self) -> None:
        now = time.monotonic()
        if now - self._results_at >= RESULTS_EVERY_S:
            self._results_at = now
            self._write_results()

    def _write_results(self) -> None:
        src = self.source
        self.ctx.write_results({"camera_source": src.description, "camera_fps": src.play_fps or src.source_fps,
                                "camera_frames_read": src.read, "camera_frames_published": src.taken,
                                "camera_frames_dropped": src.dropped, "camera_read_failures": src.failures,
                                "camera_loops": src.loops}, COLUMNS)

    def teardown(self) -> None:
        source = getattr(self, "source", None)
        if source is not None:
            source.close()
            self._write_results()

