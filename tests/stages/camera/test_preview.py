"""The preview stage: frames seen, frames missed (gaps in the source's index), the newest saved."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pipeline.stage import received
from stages.camera.preview import PreviewStage
from stages.common import messages as m


def frame(index: int) -> object:
    rgb = np.zeros((6, 8, 3), np.uint8)
    rgb[..., 0] = index  # red
    return received({"rgb": rgb}, m.FrameMeta(index=index, stamp_s=index / 20, dropped=0, source="file x.avi"),
                    seq=index + 1)


def test_it_counts_what_it_saw_and_missed_and_saves_the_newest(tmp_path: Path) -> None:
    stage = PreviewStage.for_test(dims={"H": 6, "W": 8}, run_dir=tmp_path)
    assert stage.step({"frames": None}) is None
    for i in (0, 1, 2, 5, 6, 9):
        assert stage.step({"frames": frame(i)}) is None
    stage.teardown()
    assert stage.ctx.results["fields"] == {"preview_frames": 6, "preview_missed": 4, "preview_last_index": 9}
    saved = cv2.imread(str(tmp_path / "preview.png"))  # BGR on disk
    assert saved.shape == (6, 8, 3) and tuple(saved[0, 0]) == (0, 0, 9)
