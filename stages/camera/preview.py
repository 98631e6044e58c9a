"""The preview stage: a consumer of a camera's frames that shows the source works with the runtime.

Triggered by `frames`, it counts the frames it saw and the ones it never saw (gaps in the source's
frame index: dropped at the source, or overwritten in the slot before it read them), and keeps the
newest frame, saved as `RUN/preview.png` when the run ends. Its rate and blind gaps are in the run's
profile like any stage's.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.stage import Column, Inputs, Outputs, Stage, StageContext
from stages.common import messages as m

COLUMNS = [Column("preview_frames", "frames seen", "d"), Column("preview_missed", "frames missed", "d")]


class PreviewStage(Stage):
    reads = {"frames": m.FRAMES}

    def setup(self, ctx: StageContext) -> None:
        self.seen = 0
        self.missed = 0
        self.last_index: int | None = None
        self.newest: np.ndarray | None = None

    def step(self, inputs: Inputs) -> Outputs | None:
        msg = inputs["frames"]
        if msg is None:
            return None
        meta: m.FrameMeta = msg.meta
        if self.last_index is not None and meta.index > self.last_index:
            self.missed += meta.index - self.last_index - 1
        self.last_index = meta.index
        self.seen += 1
        self.newest = np.array(msg.arrays["rgb"])
        if self.seen == 1 or self.seen % 30 == 0:
            self._write_results()
        return None

    def _write_results(self) -> None:
        self.ctx.write_results({"preview_frames": self.seen, "preview_missed": self.missed,
                                "preview_last_index": self.last_index}, COLUMNS)

    def teardown(self) -> None:
        self._write_results()
        if self.newest is not None and self.ctx.run_dir is not None:
            cv2.imwrite(str(self.ctx.run_dir / "preview.png"), cv2.cvtColor(self.newest, cv2.COLOR_RGB2BGR))
