"""Creating a graph's channels: refused up front when /dev/shm cannot hold them."""

from __future__ import annotations

import pytest

from pipeline.channels import create_graph_channels
from pipeline.checks import resolve_graph
from pipeline.errors import UserError
from pipeline.graph import parse_graph


def test_oversized_graph_is_refused_before_any_segment(run_id: str) -> None:
    doc = {"channels": {"big": {"kind": "ring", "depth": 1024,
                                "arrays": {"x": {"dtype": "float64", "shape": [4096, 4096]}}}},
           "stages": {"a": {"impl": "stages.toy:FrameSource", "rate_hz": 1, "budget_ms": 1,
                            "writes": {"frames": "big"}}}}
    with pytest.raises(UserError, match=r"need \d+ MiB of shared memory, /dev/shm has \d+ MiB free"):
        create_graph_channels(run_id, resolve_graph(parse_graph(doc, "<test>"), "<test>")[0])
