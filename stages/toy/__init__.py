"""Toy stages for tests and benchmarks: a frame source, a pass-through, a slow stage, faults.

They exercise the runtime, not robotics: no stage here looks at what the frames contain.
"""

from stages.toy.faults import FailAfter
from stages.toy.relay import LatencyProbe, PassThrough, Slow, TaggedPassThrough, WarmupPassThrough
from stages.toy.source import FrameSource

__all__ = ["FailAfter", "FrameSource", "LatencyProbe", "PassThrough", "Slow", "TaggedPassThrough", "WarmupPassThrough"]
