"""Test bodies that open DDS, run by tests/stages/ros2/netns.py inside their own network namespace:
python -m tests.stages.ros2.scenarios NAME prints one JSON line of what the test asserts on."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pipeline.stage import Received, received
from stages.common import messages as m
from stages.ros2.stage import RobotBridgeStage


def _cmd(seq: int, step: int, index: int, v: float = 0.0, w: float = 0.0, action: str | None = None,
         reason: str = "") -> Received:
    return received({"cmd": np.array([v, w, 0.0])}, m.CmdMeta(step=step, index=index, action=action, reason=reason),
                    seq=seq)


def _map(index: int) -> Received:
    s = 40
    obstacles, explored = np.zeros((s, s), bool), np.zeros((s, s), bool)
    obstacles[5, 7], explored[:, :] = True, True
    return received({"obstacles": obstacles, "explored": explored, "navigable": ~obstacles},
                    m.MapMeta(index=index, episode="e", origin_xz=(0.0, 0.0), px_per_m=10.0), seq=1)


def robot() -> dict:
    """The bridge stepped at 100 Hz against tests/stages/ros2/robot.py in another process."""
    params = {"width": 32, "height": 24, "qos": {"sensors": "reliable", "depth": 10}, "cmd_timeout_s": 0.3,
              "log_first": 1, "limits": {"v_max": 0.25, "w_max": 0.5, "radius": 0.18},
              "camera": {"height": 1.2, "pitch_deg": -20}}
    stage = RobotBridgeStage.for_test(params, dims={"S": 40, "P": 4}, rate_hz=100)
    out_file = Path(tempfile.mkdtemp()) / "robot.json"
    proc = subprocess.Popen([sys.executable, "-m", "tests.stages.ros2.robot", str(out_file)])
    obs, states, events = [], [], []
    inputs: dict = {"cmd": None, "map": None, "goal": None, "path": None}
    seq = 0
    stopped_at = None
    deadline = time.monotonic() + 40
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            out = stage.step(inputs) or {}
            if "state" in out:
                s: m.StateMeta = out["state"].meta
                states.append([s.index, s.step, s.category, s.done])
                if s.index == 0 and not events:  # answer the first state: too fast, clamped
                    seq += 1
                    inputs["cmd"] = _cmd(seq, s.step, 0, v=0.5, w=-0.9)
                    inputs["map"] = _map(0)
                    inputs["goal"] = received({}, m.GoalMeta(index=0, episode="e", id=1, kind="point", x=-1.0, z=-2.0))
                    inputs["path"] = received({"points": np.array([[0.0, 0.0], [0.0, -1.0], [-1.0, -2.0], [9, 9]])},
                                              m.PathMeta(index=0, episode="e", goal_id=1, status="ok", n=3))
                    events.append(["cmd", time.monotonic()])
                elif s.index == 0 and len(events) == 1:  # a stale one (an older step), then silence: the watchdog
                    seq += 1
                    inputs["cmd"] = _cmd(seq, 0, 0, v=0.1)
                    events.append(["stale", time.monotonic()])
                elif s.index == 1 and stopped_at is None:
                    seq += 1
                    inputs["cmd"] = _cmd(seq, s.step, 1, action="STOP", reason="found")
                    stopped_at = time.monotonic()
            if "obs" in out:
                o = out["obs"]
                obs.append({"index": o.meta.index, "stamp": o.sim_time, "r": int(o.arrays["rgb"][0, 0, 0]),
                            "g": int(o.arrays["rgb"][3, 4, 1]), "depth": float(o.arrays["depth"][2, 2]),
                            "pose": [float(v) for v in o.arrays["pose"]], "hfov": o.meta.camera.hfov_deg,
                            "height": o.meta.camera.height, "category": o.meta.category})
            time.sleep(0.01)
        rc = proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        stage.teardown()
    return {"rc": rc, "robot": json.loads(out_file.read_text()), "obs": obs, "states": states,
            "results": stage.ctx.results["fields"], "finished": stage.ctx.finished}


if __name__ == "__main__":
    print(json.dumps({"robot": robot}[sys.argv[1]]()))
