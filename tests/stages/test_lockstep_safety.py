"""Nothing in stages/ reads the wall clock or an unkeyed random stream unless it says why (lockstep's rule).

A stage's times come from `ctx.now_ns()` and its randomness from `ctx.rng(...)` (or another keyed
generator), so a lockstep run is a function of its seed. The few exceptions are listed here with the
reason; a stage that must read the wall clock declares `wall_clock_only`, and lockstep refuses it.
"""

from __future__ import annotations

import importlib
import inspect
import re
from pathlib import Path

import pytest

from pipeline.graph import parse_graph
from pipeline.lockstep_run import LockstepRun
from pipeline.stage import Stage

ROOT = Path(__file__).resolve().parents[2]
WALL_OR_STREAM = re.compile(r"time\.(monotonic|time|perf_counter)|datetime\.now|default_rng\(|np\.random\.(?!Generator)"
                            r"|\brandom\.(random|randint|choice|Random)")
ALLOWED = {  # file -> why its matches are not a lockstep hazard
    "stages/camera/source.py": "a camera's frames come on the wall clock: CameraStage is wall_clock_only",
    "stages/camera/stage.py": "CameraStage is wall_clock_only",
    "stages/record/view.py": "Viewer is wall_clock_only",
    "stages/record/sink.py": "the log times in a recording: its stamps on the wall clock epoch (not an output)",
    "stages/ros2/node.py": "ROS stamps are wall time: the bridges are wall_clock_only",
    "stages/ros2/stage.py": "RobotBridgeStage is wall_clock_only",
    "stages/ros2/sim_bridge.py": "SimBridgeStage is wall_clock_only",
    "stages/planning/calibrate.py": "an offline tool, never a stage's step: the calibration's own timings",
    "stages/planning/calibration_set.py": "an offline tool, never a stage's step: generators seeded by the set",
    "stages/sim/lighting.py": "a seeded generator at setup: the baked lighting of a scene",
    "stages/sim/render.py": "a seeded noise texture made at setup; a frame's window into it is keyed by its pose",
    "stages/sim/patterns.py": "seeded textures made at setup",
    "stages/sim/scenegen.py": "a scene generated from its own seed",
    "stages/toy/relay.py": "Slow spins for its work_ms: the work a latency model replaces",
    "stages/toy/source.py": "frame contents from a seeded generator at setup",
    "stages/vlm/service.py": "the wall time of a backend call is what the `measured` model charges",
    "stages/vlm/backends/base.py": "the default clock of a Job outside lockstep",
    "stages/vlm/backends/oracle.py": "a generator per request keyed by (seed, episode, id)",
}


def test_no_stage_module_reads_the_wall_clock_or_an_unkeyed_stream_unless_listed() -> None:
    found = {}
    for path in sorted((ROOT / "stages").rglob("*.py")):
        rel = str(path.relative_to(ROOT))
        hits = [f"{i}: {line.strip()}" for i, line in enumerate(path.read_text().splitlines(), 1)
                if WALL_OR_STREAM.search(line) and not line.strip().startswith("#")]
        if hits and rel not in ALLOWED:
            found[rel] = hits
    assert not found, f"read time through ctx.now_ns() and draw through ctx.rng(...), or list why not: {found}"
    stale = [f for f in ALLOWED if not (ROOT / f).exists()]
    assert not stale, stale


@pytest.mark.parametrize("module", ["stages.camera.stage", "stages.ros2.stage", "stages.ros2.sim_bridge"])
def test_stages_that_read_the_wall_clock_say_so(module: str) -> None:
    classes = [c for _, c in inspect.getmembers(importlib.import_module(module), inspect.isclass)
               if issubclass(c, Stage) and c is not Stage and c.__module__ == module]
    assert classes and all(c.wall_clock_only for c in classes)


def test_lockstep_refuses_a_wall_clock_stage_in_one_line(tmp_path: Path) -> None:
    doc = {"clock": "lockstep", "channels": {"frames": {"kind": "slot"}},
           "stages": {"camera": {"impl": "stages.camera.stage:CameraStage", "rate_hz": 10, "budget_ms": 50,
                                 "writes": ["frames"], "params": {"source": "rtsp://127.0.0.1:9/none"}}}}
    from pipeline.errors import UserError

    with pytest.raises(UserError, match=r"^g.yaml: stages.camera: stages.camera.stage:CameraStage cannot run in "
                                        r"lockstep \(a camera delivers frames on the wall clock\)$"):
        LockstepRun(parse_graph(doc, "g.yaml"), "g.yaml", tmp_path)
