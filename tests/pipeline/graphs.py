"""Small graph documents for the runtime tests."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

FRAME = {"rgb": {"dtype": "uint8", "shape": [60, 80, 3]}}


def toy_chain(camera_hz: float = 30, detector_hz: float = 5, work_ms: float = 20) -> dict[str, Any]:
    """camera (timer) -> relay (trigger) -> detector (slow, timer)."""
    def frame() -> dict[str, Any]:
        return copy.deepcopy(FRAME)

    return {
        "clock": "real",
        "channels": {
            "frames": {"kind": "slot", "arrays": frame(), "meta_max": 256},
            "relayed": {"kind": "slot", "arrays": frame(), "meta_max": 256},
            "detections": {"kind": "ring", "depth": 16, "arrays": frame(), "meta_max": 256},
        },
        "stages": {
            "camera": {"impl": "stages.toy:FrameSource", "rate_hz": camera_hz, "budget_ms": 10,
                       "writes": ["frames"]},
            "relay": {"impl": "stages.toy:PassThrough", "trigger": "in", "budget_ms": 10,
                      "reads": {"in": "frames"}, "writes": {"out": "relayed"}},
            "detector": {"impl": "stages.toy:Slow", "rate_hz": detector_hz, "budget_ms": work_ms * 2 + 20,
                         "reads": {"in": "relayed"}, "writes": {"out": "detections"},
                         "params": {"work_ms": work_ms}},
        },
    }


def write_graph(tmp_path: Path, doc: Any, name: str = "graph.yaml") -> str:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc) if not isinstance(doc, str) else doc)
    return str(path)
