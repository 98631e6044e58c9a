"""Toy stages for tests and benchmarks: a frame source, a pass-through, a slow stage, faults, a burst,
a countdown, and stages with shape symbols (a grid and its row sums).

They exercise the runtime, not robotics: no stage here looks at what the frames contain.
"""

from stages.toy.burst import Burst, Countdown
from stages.toy.faults import FailAfter
from stages.toy.grid import Grid, RowSums
from stages.toy.relay import LatencyProbe, PassThrough, Slow, TaggedPassThrough, WarmupPassThrough
from stages.toy.source import FrameSource

__all__ = ["Burst", "Countdown", "FailAfter", "FrameSource", "Grid", "LatencyProbe", "PassThrough", "RowSums", "Slow",
           "TaggedPassThrough", "WarmupPassThrough"]
