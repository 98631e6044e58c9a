"""FrameSource: publishes frames of its output channel's shape, stamped, numbered in their ends."""

from __future__ import annotations

import numpy as np

from pipeline.ports import Port
from pipeline.stage import Inputs, Out, Outputs, Stage, StageContext, StageParams


class FrameSourceParams(StageParams):
    seed: int = 0


class FrameSource(Stage):
    """Writes one frame per tick to port `frames`, of whatever arrays its channel holds; the frame
    number is in the first and last 8 bytes of the first array, so readers can check it is whole."""

    Params = FrameSourceParams
    writes = {"frames": Port(any_arrays=True, kind=None)}

    def setup(self, ctx: StageContext) -> None:
        rng = np.random.default_rng(ctx.params.seed)
        self.frames = {ch: {a.name: rng.integers(0, 255, a.shape).astype(a.dtype) for a in spec.arrays}
                       for ch, spec in ctx.writes.items()}
        self.count = 0

    def step(self, inputs: Inputs) -> Outputs:
        self.count += 1
        out = {}
        for ch, arrays in self.frames.items():
            first = next(iter(arrays.values()), None)
            if first is not None and first.nbytes >= 16:
                words = first.reshape(-1).view(np.uint8)
                words[:8] = np.frombuffer(np.uint64(self.count).tobytes(), np.uint8)
                words[-8:] = words[:8]
            out[ch] = Out(arrays, {"frame": self.count, "origin_ns": self.ctx.now_ns()},
                          frame_id=self.count)
        return out
