"""The recorder and the replay over real channels (`LocalPipeline`, one process, stepped in order): what a
consumer read is what the file holds, raw and as Foxglove schemas, and a replay feeds a consumer the
same messages; the replay's timing on a fake clock; the one-line errors of the commands."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from pipeline.checks import resolve_graph
from pipeline.cli import main
from pipeline.errors import UserError
from pipeline.graph import Graph, parse_graph
from pipeline.local import LocalPipeline
from pipeline.lockstep import ORIGIN_NS
from pipeline.lockstep_run import LockstepRun
from pipeline.stage import Received, StageContext, received
from shm import ArraySpec, MessageSpec
from shm.cell import Message
from stages.record import raw
from stages.record.recorder import Recorder
from stages.record.recording import Recording
from stages.record.replay import Replay
from stages.record.transform import add_recorder, with_replay, without_stages
from tests.pipeline.graphs import write_graph
from tests.stages.builders import RECORDED, Collect, record_graph_doc

CHANNELS = RECORDED


def graph_doc() -> dict[str, Any]:
    return record_graph_doc()


def resolved(doc: dict[str, Any]) -> Graph:
    return resolve_graph(parse_graph(doc, "g.yaml"), "g.yaml")[0]


def same(a: Received | Message, b: Received | Message, stamps: bool = True) -> bool:
    fields = ("seq", "write_ns", "sim_time", "frame_id", "meta") if stamps else ("sim_time", "frame_id", "meta")
    return all(getattr(a, f) == getattr(b, f) for f in fields) and a.arrays.keys() == b.arrays.keys() and all(
        np.asarray(a.arrays[k]).tobytes() == np.asarray(b.arrays[k]).tobytes() for k in a.arrays)


@pytest.fixture
def recording(tmp_path: Path, run_id: str) -> tuple[Path, dict[str, list[Received]], dict[str, Any]]:
    graph = add_recorder(resolved(graph_doc()), ",".join(CHANNELS), "g.yaml")
    with LocalPipeline(graph, run=run_id, run_dir=tmp_path) as p:
        p.step_all(6)
        results = p.stages["recorder"].ctx
    return tmp_path / "run.mcap", Collect.got.pop(run_id), results.results["fields"]


def test_the_recording_holds_what_was_published_raw_and_as_foxglove_schemas(recording) -> None:
    path, published, fields = recording
    assert fields["record_messages"] == 6 * 5 and fields["record_dropped"] == 0  # 2 events a step
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        schemas = {ch.topic: (summary.schemas[ch.schema_id].name, summary.schemas[ch.schema_id].encoding,
                              ch.message_encoding) for ch in summary.channels.values()}
        f.seek(0)
        got: dict[str, list[Message]] = {ch: [] for ch in CHANNELS}
        layouts = {}
        for schema, ch, msg in make_reader(f).iter_messages(topics=[raw.topic_of(c) for c in CHANNELS]):
            layouts[ch.topic] = raw.parse_layout(schema.data)
            got[ch.metadata["rtnav.channel"]].append(raw.decode(msg.data, layouts[ch.topic].arrays))
    assert schemas["/goal/pose"] == ("foxglove.PoseInFrame", "protobuf", "protobuf")
    assert schemas["/path/poses"] == ("foxglove.PosesInFrame", "protobuf", "protobuf")
    for ch in CHANNELS:  # every channel raw; the toy ones (no meta schema) raw only
        assert schemas[raw.topic_of(ch)] == (raw.SCHEMA_NAME, raw.SCHEMA_ENCODING, raw.MESSAGE_ENCODING)
    assert len(schemas) == 6
    assert layouts[raw.topic_of("frames")].arrays == (ArraySpec("rgb", "uint8", (6, 8, 3)),)
    assert layouts[raw.topic_of("events")].kind == "ring"
    for ch in CHANNELS:
        assert len(got[ch]) == len(published[ch]) > 0
        assert all(same(a, b) for a, b in zip(got[ch], published[ch], strict=True)), ch


def test_a_replay_feeds_the_consumer_the_same_messages(recording, tmp_path: Path, run_id: str) -> None:
    path, published, _ = recording
    graph = with_replay(resolved(graph_doc()), str(path), "g.yaml", speed="fast")
    assert set(graph.stages) == {"collect", "replay"}  # every writer replaced
    replay_run = f"{run_id}-replay"
    with LocalPipeline(graph, run=replay_run, run_dir=tmp_path) as p:
        ctx = p.stages["replay"].ctx
        for _ in range(50):
            p.step_all()
            if p.stages["replay"].pending is None:
                break
        p.step_all()
        assert ctx.results["fields"]["replay_messages"] == 30
    got = Collect.got.pop(replay_run)
    for ch in CHANNELS:
        assert len(got[ch]) == len(published[ch])
        assert all(same(a, b, stamps=False) for a, b in zip(got[ch], published[ch], strict=True)), ch
        assert [r.seq for r in got[ch]] == list(range(1, len(got[ch]) + 1))  # the replay's own sequence


def _tiny_recording(tmp_path: Path) -> Path:
    """A slot `a` at 0, 10, 20 ms (two of them at 20 ms) and a ring `r` of three at 5 ms."""
    tmp_path.mkdir(exist_ok=True)
    ctx = StageContext.for_test(Recorder, {"channels": {"a": {"kind": "slot"}, "r": {"kind": "ring"}}},
                                run_dir=tmp_path)
    ctx.reads = {p: MessageSpec((ArraySpec("v", "int64", (1,)),), meta_max=64) for p in ("a", "r")}
    rec = Recorder()
    rec.ctx = ctx
    rec.setup(ctx)

    def msg(seq: int, t_ms: float) -> Received:
        r = received({"v": np.array([seq])}, {"seq": seq}, seq=seq)
        r.write_ns = int(t_ms * 1e6)
        return r

    rec.step({"a": msg(1, 0)})
    rec.step({"r": [msg(1, 5), msg(2, 5), msg(3, 5)]})
    rec.step({"a": msg(2, 10)})
    rec.step({"a": msg(3, 20)})
    rec.step({"a": msg(4, 20)})
    rec.teardown()
    return tmp_path / "run.mcap"


def test_replay_keeps_the_recorded_timing_and_order(tmp_path: Path) -> None:
    path = _tiny_recording(tmp_path)
    stage = Replay.for_test({"path": str(path), "channels": {"a": {"kind": "slot"}, "r": {"kind": "ring"}},
                             "speed": "recorded", "linger_s": 0})
    now = [1_000_000_000]
    stage.ctx.clock_ns = lambda: now[0]

    def at(ms: float) -> dict[str, Any]:
        now[0] = 1_000_000_000 + int(ms * 1e6)
        out = stage.step({}) or {}
        return {k: [o.meta["seq"] for o in v] if isinstance(v, list) else v.meta["seq"] for k, v in out.items()}

    assert at(0) == {"a": 1}
    assert at(4) == {}
    assert at(6) == {"r": [1, 2, 3]}  # a ring takes every message due
    assert at(9.9) == {}
    assert at(10) == {"a": 2}
    assert at(25) == {"a": 3}  # two due for a slot: one a step, in order
    assert stage.ctx.finished is None
    assert at(25) == {"a": 4}
    assert stage.ctx.finished is not None and stage.ctx.results["fields"]["replay_messages"] == 7
    fast = Replay.for_test({"path": str(path), "channels": {"a": {"kind": "slot"}}, "speed": "fast"})
    assert [fast.step({})["a"].meta["seq"] for _ in range(4)] == [1, 2, 3, 4]  # one a step, not waiting


def test_user_mistakes_are_one_line(recording, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    graph = write_graph(tmp_path, graph_doc())
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n not really")
    cases = [(["run", graph, "--record", "frames,nope"], "--record: no channel 'nope' in"),
             (["replay", str(tmp_path / "none.mcap"), graph], "none.mcap: no such file"),
             (["replay", str(bad), graph], "bad.mcap: not a recording this runtime can read"),
             (["replay", graph, graph], "graph.yaml: not a recording this runtime can read"),
             (["replay", str(recording[0]), graph, "--channels", "goal"],
              "replay: stage 'planner' writes 'path', which"),
             (["replay", str(recording[0]), graph, "--without", "nobody"], "--without: no stage 'nobody' in"),
             (["replay", str(recording[0]), graph, "--speed", "-1"], "--speed -1: expected recorded, fast or")]
    for argv, want in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert want in err and err.count("\n") == 1, err
    only_goal = with_replay(without_stages(resolved(graph_doc()), "collect", "g.yaml"), str(recording[0]), "g.yaml",
                            only="goal")  # the goal's writer goes; its path channel has no reader left
    assert set(only_goal.stages) == {"camera", "burst", "replay"} and "path" not in only_goal.channels
    with pytest.raises(UserError, match="none of its channels"):
        with_replay(resolved(graph_doc()), str(_tiny_recording(tmp_path / "tiny")), "g.yaml")


def _messages(path: Path) -> list[tuple[str, Message]]:
    rec = Recording(path)
    try:
        return list(rec.messages())
    finally:
        rec.close()


def test_a_lockstep_replay_publishes_each_message_at_its_recorded_virtual_time(tmp_path: Path, run_id: str) -> None:
    path = _tiny_recording(tmp_path / "tiny")
    doc = {"clock": "lockstep",
           "channels": {"a": {"kind": "slot", "meta_max": 64, "arrays": {"v": {"dtype": "int64", "shape": [1]}}},
                        "r": {"kind": "ring", "depth": 8, "meta_max": 64,
                              "arrays": {"v": {"dtype": "int64", "shape": [1]}}},
                        "b": {"kind": "slot"}},
           "stages": {"replay": {"impl": "stages.record.replay:Replay", "rate_hz": 200, "budget_ms": 20,
                                 "writes": ["a", "r"], "params": {"path": str(path), "linger_s": 0.1,
                                                                  "channels": {"a": {"kind": "slot"},
                                                                               "r": {"kind": "ring"}}}},
                      "relay": {"impl": "stages.toy:PassThrough", "trigger": "in", "budget_ms": 10,
                                "reads": {"in": "a"}, "writes": {"out": "b"}, "latency": {"fixed_ms": 3}}}}
    graph = add_recorder(resolved(doc), "a,r,b", "g.yaml")
    recorder = graph.stages["recorder"].model_copy(update={"rate_hz": 1000})  # a tick a ms: it sees every message
    graph = graph.model_copy(update={"stages": {**graph.stages, "recorder": recorder}})
    runs = []
    for k in range(2):
        run_dir = tmp_path / f"{run_id}-{k}"
        run_dir.mkdir()
        summary = LockstepRun(graph, "g.yaml", run_dir, in_process=True).run()
        assert summary["stop_reason"] == "finished: end of the recording (7 messages replayed)", summary
        assert summary["replay_messages"] == 7 and summary["record_dropped"] == 0
        runs.append((_messages(run_dir / "run.mcap"), json.loads((run_dir / "lockstep.json").read_text())))
    (got, ls_a), (again, ls_b) = runs
    ms = [(ch, (m.write_ns - ORIGIN_NS) / 1e6, m.meta["seq"]) for ch, m in got]
    # a at 0, 10, 20, 20 ms recorded: out at those virtual times (the second one of 20 ms a tick later: one a step);
    # r's three at 5 ms together; the relay's copies of a 3 ms (its latency) after each
    assert ms == [("a", 0.0, 1), ("b", 3.0, 1), ("r", 5.0, 1), ("r", 5.0, 2), ("r", 5.0, 3), ("a", 10.0, 2),
                  ("b", 13.0, 2), ("a", 20.0, 3), ("b", 23.0, 3), ("a", 25.0, 4), ("b", 28.0, 4)]
    assert len(got) == len(again) and all(
        ca == cb and same(x, y) for (ca, x), (cb, y) in zip(got, again, strict=True))  # stamps included
    assert ls_a["digests"] == ls_b["digests"] and ls_a["digests"]["relay"]["messages"] == 4


def test_two_lockstep_replays_of_a_recording_are_identical(recording, tmp_path: Path, run_id: str,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    path, published, _ = recording
    monkeypatch.setattr("pipeline.cli.write_plots", lambda run_dir, profile: None)  # 90% of the time, not tested here
    graph = write_graph(tmp_path, graph_doc())
    outs = [tmp_path / f"{run_id}-lockstep-{k}" for k in range(2)]
    for out in outs:
        assert main(["replay", str(path), graph, "--clock", "lockstep", "--in-process", "--quiet", "--out", str(out),
                     "--record", ",".join(CHANNELS)]) == 0
    a, b = (json.loads((o / "lockstep.json").read_text())["digests"] for o in outs)
    assert a == b and a["replay"]["messages"] == sum(len(v) for v in published.values())
    first, second = (_messages(o / "run.mcap") for o in outs)
    assert len(first) == len(second) > 0 and all(
        ca == cb and same(x, y) for (ca, x), (cb, y) in zip(first, second, strict=True))
    for ch in CHANNELS:  # the replay's k-th message of a channel is the k-th published live (a recorder at 100 Hz
        # misses some of the replay's 200 Hz: gaps in the sequence)
        replayed = [x for c, x in first if c == ch]
        assert replayed and all(same(x, published[ch][x.seq - 1], stamps=False) for x in replayed), ch
