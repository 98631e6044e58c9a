"""End to end under the supervisor, once: `replay` of a recording into a graph, recorded again with
`--record`: the messages that crossed the processes are the recorded ones."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import yaml

from pipeline.checks import resolve_graph
from pipeline.graph import parse_graph
from pipeline.local import LocalPipeline
from stages.record.recording import Recording
from stages.record.transform import add_recorder
from tests.stages.builders import record_graph_doc


def test_replay_under_the_supervisor_publishes_the_recorded_messages(tmp_path: Path, run_id: str) -> None:
    doc = record_graph_doc()
    channels = ",".join(doc["channels"])
    graph = add_recorder(resolve_graph(parse_graph(doc, "g.yaml"), "g.yaml")[0], channels, "g.yaml")
    first = tmp_path / "first"
    first.mkdir()
    with LocalPipeline(graph, run=run_id, run_dir=first) as p:
        for _ in range(5):  # 50 ms apart, replayed so: the second recorder (100 Hz) takes every one
            p.step_all()
            time.sleep(0.05)
    (tmp_path / "g.yaml").write_text(yaml.safe_dump(doc))
    again = tmp_path / f"pytest{run_id.removeprefix('pytest')}-again"  # the run id starts with the test prefix
    out = subprocess.run([sys.executable, "-m", "pipeline", "replay", str(first / "run.mcap"), str(tmp_path / "g.yaml"),
                          "--record", channels, "--out", str(again), "--duration", "60"],
                         capture_output=True, text=True, timeout=90)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    assert "stage replay finished: end of the recording (25 messages replayed)" in out.stdout
    a, b = Recording(first / "run.mcap"), Recording(again / "run.mcap")
    try:
        old, new = list(a.messages()), list(b.messages())
    finally:
        a.close()
        b.close()
    # the replay numbers each channel's messages 1, 2, ... in the recorded order: the second recorder's message of
    # seq k is the first recording's k-th on that channel (one the second recorder missed, on a loaded machine,
    # is a gap it counts)
    summary = json.loads((again / "summary.json").read_text())
    assert len(new) + summary["record_dropped"] == 25 and len(new) >= 20, out.stdout
    for ch in record_graph_doc()["channels"]:
        before = [x for c, x in old if c == ch]
        after = [y for c, y in new if c == ch]
        assert after and [y.seq for y in after] == sorted({y.seq for y in after})
        for y in after:
            x = before[y.seq - 1]
            assert (x.sim_time, x.frame_id, x.meta) == (y.sim_time, y.frame_id, y.meta)
            assert all(x.arrays[k].tobytes() == y.arrays[k].tobytes() for k in x.arrays)
