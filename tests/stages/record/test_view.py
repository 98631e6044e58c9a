"""The live view: its WebSocket server on 127.0.0.1 seen by a client (in a network namespace with only
loopback), its Rerun recording, and the channels `--view` picks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.checks import resolve_graph
from pipeline.errors import UserError
from pipeline.graph import parse_graph
from pipeline.stage import received
from stages.common import messages as m
from stages.record.rerun_sink import central_bounds
from stages.record.view import Viewer
from stages.record.view_transform import add_viewer
from tests.stages.builders import CAMERA, goal, path, record_graph_doc, state
from tests.stages.ros2.netns import ROOT, isolated_command


def test_a_client_on_loopback_sees_the_channels_advertised_and_a_message_arrive() -> None:
    out = subprocess.run(isolated_command([sys.executable, "-m", "tests.stages.record.view_probe"]),
                         capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT,
                         timeout=60)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen["bound"] == ["0100007F"]  # listening on 127.0.0.1 only
    assert seen["protocol"] == "foxglove.sdk.v1" and seen["server_info"] == "serverInfo"
    assert seen["advertised"] == {"/goal/pose": "foxglove.PoseInFrame", "/path/poses": "foxglove.PosesInFrame",
                                  "/rtnav/timing": "rtnav.Timing"}
    assert seen["message"] == {"sub": 1, "bytes": seen["message"]["bytes"], "world": True}
    assert seen["message"]["bytes"] > 20


def test_view_to_an_rrd_file(tmp_path: Path) -> None:
    rrd = tmp_path / "view.rrd"
    channels = {"obs": "obs", "detections": "detections", "map": "map", "frontiers": "frontiers", "goal": "goal",
                "path": "path", "state": "state"}
    stage = Viewer.for_test({"channels": {c: {"kind": "slot", "convert": k} for c, k in channels.items()},
                             "rrd": str(rrd), "max_hz": 1000})
    obs_meta = {"camera": CAMERA.model_dump()}
    det = m.DetectionsMeta(index=0, n=1, labels=["couch"], category="couch", target_labels=["couch"], camera=CAMERA)
    s = 20
    mapped = {"obstacles": np.eye(s, dtype=bool), "explored": np.ones((s, s), bool)}
    stage.step({"obs": received({"rgb": np.zeros((4, 6, 3), np.uint8), "depth": np.ones((4, 6), np.float32),
                                 "pose": np.zeros(4)}, obs_meta),
                "detections": received({"boxes": np.array([[0, 0, 2, 2]], np.float32), "scores": np.ones(1)}, det),
                "map": received(mapped, {"origin_xz": [0.0, 0.0], "px_per_m": 4.0}),
                "frontiers": received({"waypoints": np.ones((3, 2))}, {"n": 2}),
                "goal": goal("point", x=1.0), "path": path([(0, 0), (1, 1)]), "state": state(1)})
    assert stage.shown == 7 and stage.skipped == 0
    stage.teardown()
    data = rrd.read_bytes()
    assert data[:3] == b"RRF" and len(data) > 1000
    assert central_bounds(1000) == (250, 750, 250, 750)  # where the map view opens


def test_view_picks_the_channels_it_can_show() -> None:
    graph = resolve_graph(parse_graph(record_graph_doc(), "g.yaml"), "g.yaml")[0]
    viewed = add_viewer(graph, "g.yaml")
    d = viewed.stages["viewer"]
    assert set(d.reads) == {"goal", "path"}  # the toy channels have no view
    assert d.params["port"] == 8765 and d.params["rrd"] is None
    with pytest.raises(UserError, match="expected nothing"):
        add_viewer(graph, "g.yaml", "view.txt")
    toy = {k: v for k, v in record_graph_doc().items()}
    toy["stages"] = {k: v for k, v in toy["stages"].items() if k in ("camera", "burst")}
    toy["channels"] = {k: v for k, v in toy["channels"].items() if k in ("frames", "events")}
    with pytest.raises(UserError, match=r"--view: no channel of g\.yaml has a view"):
        add_viewer(resolve_graph(parse_graph(toy, "g.yaml"), "g.yaml")[0], "g.yaml")


def test_a_view_skips_what_is_newer_than_its_rate(tmp_path: Path) -> None:
    stage = Viewer.for_test({"channels": {"goal": {"kind": "slot", "convert": "goal"}}, "max_hz": 1,
                             "rrd": str(tmp_path / "v.rrd")})  # no server: a socket only in a namespace
    try:
        for seq in (1, 2, 4):
            g = goal("point", gid=seq)
            g.seq = seq
            stage.step({"goal": g})
        assert (stage.shown, stage.skipped, sum(stage.new.dropped.values())) == (1, 2, 1)
    finally:
        stage.teardown()
