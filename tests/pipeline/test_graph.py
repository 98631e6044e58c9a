"""Graph files: a valid one passes; each malformed one gets its one-line error naming the field."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from pipeline.checks import check_graph, topological_order
from pipeline.cli import main
from pipeline.errors import GraphError
from pipeline.graph import load_doc, load_graph, merge
from tests.pipeline.graphs import FRAME, toy_chain, write_graph


def check_file(path: str) -> None:
    check_graph(load_graph(path), path)


def test_valid_graph_passes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_graph(tmp_path, toy_chain())
    assert main(["check", path]) == 0
    assert "ok (3 stages, 3 channels, clock real)" in capsys.readouterr().out
    assert topological_order(load_graph(path)) == ["camera", "relay", "detector"]


def set_in(doc: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    keys = dotted.split(".")
    node = doc
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value
    return doc


def cycle(doc: dict[str, Any]) -> dict[str, Any]:
    doc["channels"]["back"] = {"kind": "slot", "arrays": FRAME}
    doc["stages"]["relay"]["reads"] = {"in": "back"}
    doc["stages"]["detector"].pop("rate_hz")
    doc["stages"]["detector"]["trigger"] = "in"
    doc["stages"]["detector"]["impl"] = "stages.toy:FailAfter"
    doc["stages"]["detector"]["params"] = {}
    doc["stages"]["detector"]["writes"] = {"out": "back"}
    doc["channels"].pop("detections")
    return doc


CASES: list[tuple[str, Callable[[dict[str, Any]], Any], str]] = [
    ("unknown key", lambda d: set_in(d, "stages.camera.rate", 5), "stages.camera.rate: unknown key (expected one of: impl,"),
    ("unknown top key", lambda d: set_in(d, "clok", "real"), "clok: unknown key"),
    ("wrong type", lambda d: set_in(d, "stages.camera.rate_hz", "fast"), "stages.camera.rate_hz: Input should be a valid"),
    ("negative rate", lambda d: set_in(d, "stages.camera.rate_hz", -1), "stages.camera.rate_hz: Input should be greater than 0"),
    ("bad clock", lambda d: set_in(d, "clock", "fast"), "clock: Input should be 'real', 'sync' or 'lockstep'"),
    ("missing budget", lambda d: d["stages"]["camera"].pop("budget_ms") and d, "stages.camera.budget_ms: required"),
    ("rate and trigger", lambda d: set_in(d, "stages.relay.rate_hz", 5), "stages.relay: give exactly one of rate_hz"),
    ("unknown channel", lambda d: set_in(d, "stages.relay.reads", {"in": "nowhere"}),
     "stages.relay.reads.in: unknown channel 'nowhere'"),
    ("missing writer", lambda d: set_in(d, "stages.camera.writes", []), "stages.relay.reads.in: channel 'frames' has no writer"),
    ("two writers", lambda d: set_in(d, "stages.relay.writes", {"out": "frames"}),
     "stages.relay.writes.out: channel 'frames' is already written by stage 'camera'"),
    ("listed twice", lambda d: set_in(d, "stages.camera.writes", ["frames", "frames"]),
     "stages.camera.writes: channel 'frames' is listed twice"),
    ("trigger not read", lambda d: set_in(d, "stages.relay.trigger", "out"),
     "stages.relay.trigger: 'out' must be one of the stage's read ports ['in']"),
    ("unknown port", lambda d: set_in(d, "stages.relay.reads", {"in": "frames", "extra": "frames"}),
     "stages.relay.reads.extra: PassThrough has no port 'extra' (its reads: in)"),
    ("unmapped port", lambda d: set_in(d, "stages.detector.reads", {}),
     "stages.detector.reads: port 'in' of Slow is not mapped to a channel (its reads: in)"),
    ("array shape", lambda d: set_in(d, "channels.latency", {"kind": "slot", "arrays": {"e2e_us": {"dtype": "float64", "shape": [2]}}})
     and set_in(d, "stages.probe", {"impl": "stages.toy:LatencyProbe", "trigger": "in", "budget_ms": 5,
                                    "reads": {"in": "detections"}, "writes": {"latency": "latency"}}),
     "stages.probe.writes.latency: channel 'latency' array e2e_us is float64[2], expected float64[1]: does not match"),
    ("trigger cycle", cycle, "trigger cycle"),
    ("impl form", lambda d: set_in(d, "stages.camera.impl", "stages.toy.FrameSource"),
     "stages.camera.impl: expected 'package.module:Class'"),
    ("impl module", lambda d: set_in(d, "stages.camera.impl", "nosuch.module:X"),
     "stages.camera.impl: cannot import module 'nosuch.module'"),
    ("impl class", lambda d: set_in(d, "stages.camera.impl", "stages.toy:Nope"), "stages.camera.impl: module 'stages.toy' has no 'Nope'"),
    ("impl not a stage", lambda d: set_in(d, "stages.camera.impl", "pipeline.graph:Graph"), "is not a Stage class"),
    ("bad param", lambda d: set_in(d, "stages.detector.params", {"work_ms": -5}),
     "stages.detector.params.work_ms: Input should be greater than or equal to 0"),
    ("unknown param", lambda d: set_in(d, "stages.detector.params", {"speed": 2}),
     "stages.detector.params.speed: unknown parameter of Slow (accepted: work_ms, mode)"),
    ("types differ", lambda d: set_in(d, "channels.relayed.arrays", {"rgb": {"dtype": "float32", "shape": [60, 80, 3]}}),
     "must hold the same arrays as channel"),
    ("bad dtype", lambda d: set_in(d, "channels.frames.arrays.rgb.dtype", "complex64"), "channels.frames.arrays: array 'rgb'"),
    ("bad shape", lambda d: set_in(d, "channels.frames.arrays.rgb.shape", [0, 3]), "channels.frames.arrays: array 'rgb': shape"),
    ("bad kind", lambda d: set_in(d, "channels.frames.kind", "queue"), "channels.frames.kind: Input should be 'slot' or 'ring'"),
    ("cpu", lambda d: set_in(d, "stages.camera.cpu", [64]), "stages.camera.cpu[0]: CPU 64 does not exist"),
    ("name", lambda d: set_in(d, "channels", {"_x": {"kind": "slot"}, **d["channels"]}), "channels._x: name must start"),
]


@pytest.mark.parametrize(("label", "mutate", "expected"), CASES, ids=[c[0] for c in CASES])
def test_malformed_graph_names_the_field(tmp_path: Path, label: str, mutate: Callable, expected: str) -> None:
    doc = toy_chain()
    mutate(doc)
    path = write_graph(tmp_path, doc)
    with pytest.raises(GraphError) as info:
        check_file(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: "), msg
    assert expected in msg, msg
    assert "\n" not in msg


def test_not_yaml_and_missing_file(tmp_path: Path) -> None:
    path = write_graph(tmp_path, "stages: [unclosed\n")
    with pytest.raises(GraphError, match="line 2: not valid YAML"):
        check_file(path)
    with pytest.raises(GraphError, match="no such file"):
        check_file(str(tmp_path / "nope.yaml"))
    with pytest.raises(GraphError, match="expected a mapping"):
        check_file(write_graph(tmp_path, "- a\n- b\n", "list.yaml"))


def test_cli_error_is_one_line_without_traceback(tmp_path: Path) -> None:
    doc = set_in(toy_chain(), "stages.camera.rate_hz", "fast")
    path = write_graph(tmp_path, doc)
    out = subprocess.run([sys.executable, "-m", "pipeline", "check", path], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr
    assert "stages.camera.rate_hz" in out.stderr
    out = subprocess.run([sys.executable, "-m", "pipeline", "run"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr


def test_extends_merges_and_null_removes(tmp_path: Path) -> None:
    base = toy_chain()
    write_graph(tmp_path, base, "base.yaml")
    child = {"extends": "base.yaml", "stages": {"detector": {"params": {"work_ms": 7}}, "camera": {"rate_hz": 10}}}
    graph = load_graph(write_graph(tmp_path, child, "child.yaml"))
    assert graph.stages["detector"].params == {"work_ms": 7} and graph.stages["camera"].rate_hz == 10
    assert graph.stages["relay"].reads == {"in": "frames"}  # untouched entries come from the base
    gone = {"extends": "base.yaml", "stages": {"detector": None}, "channels": {"detections": None}}
    graph = load_graph(write_graph(tmp_path, gone, "gone.yaml"))
    assert set(graph.stages) == {"camera", "relay"} and "detections" not in graph.channels


MERGES: list[tuple[str, Any, Any, Any]] = [
    ("mappings merge key by key", {"a": 1, "b": {"c": 2}}, {"b": {"d": 3}}, {"a": 1, "b": {"c": 2, "d": 3}}),
    ("null removes a key", {"a": 1, "b": 2}, {"b": None}, {"a": 1}),
    ("a scalar replaces", {"a": {"b": 1}}, {"a": 3}, {"a": 3}),
    ("the same name merges", {"name": "oracle", "median_ms": 800, "sigma": 0.3}, {"name": "oracle", "median_ms": 0},
     {"name": "oracle", "median_ms": 0, "sigma": 0.3}),
    ("no name in the overlay merges", {"name": "centernet", "runner": "auto-320"}, {"threshold": 0.3},
     {"name": "centernet", "runner": "auto-320", "threshold": 0.3}),
    ("another name replaces whole", {"name": "centernet", "runner": "auto-320"}, {"name": "semantic"},
     {"name": "semantic"}),
    ("another name, nested", {"params": {"backend": {"name": "centernet", "runner": "auto-320"}, "masks": True}},
     {"params": {"backend": {"name": "semantic", "seed": 3}}},
     {"params": {"backend": {"name": "semantic", "seed": 3}, "masks": True}}),
    ("another name drops the overlay's nulls", {"name": "local", "n_ctx": 512}, {"name": "oracle", "seed": None},
     {"name": "oracle"}),
    ("a name only in the base merges", {"name": "local", "n_ctx": 512}, {"n_ctx": 256}, {"name": "local", "n_ctx": 256}),
]


@pytest.mark.parametrize(("base", "over", "expected"), [c[1:] for c in MERGES], ids=[c[0] for c in MERGES])
def test_merge_rule(base: Any, over: Any, expected: Any) -> None:
    assert merge(base, over) == expected


def test_extends_replaces_a_backend_of_another_name(tmp_path: Path) -> None:
    base = toy_chain()
    base["stages"]["detector"]["params"] = {"work_ms": 3, "mode": {"name": "spin", "x": 1}}
    write_graph(tmp_path, base, "base.yaml")
    child = {"extends": "base.yaml", "stages": {"detector": {"params": {"mode": {"name": "sleep"}}}}}
    doc = load_doc(write_graph(tmp_path, child, "child.yaml"))
    assert doc["stages"]["detector"]["params"] == {"work_ms": 3, "mode": {"name": "sleep"}}


@pytest.mark.parametrize(("doc", "expected"), [
    ({"extends": "nope.yaml", "stages": {}}, "extends: nope.yaml: no such file"),
    ({"extends": "self.yaml", "stages": {}}, "extends: self.yaml extends itself"),
    ({"extends": 3, "stages": {}}, "extends: expected the path of a graph file"),
])
def test_bad_extends_is_one_line(tmp_path: Path, doc: dict, expected: str) -> None:
    with pytest.raises(GraphError, match=expected):
        load_graph(write_graph(tmp_path, doc, "self.yaml"))


def test_set_overrides_are_typed_and_validated_like_the_file(tmp_path: Path) -> None:
    path = write_graph(tmp_path, toy_chain())
    graph = load_graph(path, ["stages.detector.params.work_ms=12", "stages.camera.rate_hz=15",
                              "stages.detector.reads.in=frames", "clock=sync"])
    assert graph.stages["detector"].params == {"work_ms": 12} and graph.stages["camera"].rate_hz == 15.0
    assert graph.stages["detector"].reads == {"in": "frames"} and graph.clock == "sync"
    for sets, expected in ((["stages.detector.params.work_ms=-1"], "stages.detector.params.work_ms: Input should be"),
                           (["stages.detector.params.speed=2"], "stages.detector.params.speed: unknown parameter"),
                           (["stages.nosuch.params.x=1"], "stages.nosuch: --set stages.nosuch.params.x: no such stage"),
                           (["stages.camera.rate_hz.x=1"], "stages.camera.rate_hz: --set stages.camera.rate_hz.x: not a"),
                           (["stages.camera.rate_hz"], "--set: 'stages.camera.rate_hz': expected FIELD=VALUE")):
        with pytest.raises(GraphError, match=expected):
            check_graph(load_graph(path, sets), path)


def test_cli_set_error_is_one_line_exit_2(tmp_path: Path) -> None:
    path = write_graph(tmp_path, toy_chain())
    out = subprocess.run([sys.executable, "-m", "pipeline", "check", path, "--set", "stages.detector.params.mode=fast"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "Traceback" not in out.stderr
    assert "stages.detector.params.mode: Input should be 'sleep' or 'spin'" in out.stderr
    ok = subprocess.run([sys.executable, "-m", "pipeline", "check", path, "--set", "stages.detector.params.mode=spin"],
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr


def test_the_shipped_graphs_check() -> None:
    root = Path(__file__).parents[2] / "profiles"
    for path in sorted(root.glob("*.yaml")):
        check_graph(load_graph(path), str(path))


def test_run_short_forms_need_a_stage_that_takes_them(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_graph(tmp_path, toy_chain())
    assert main(["run", path, "--limit", "2", "--out", str(tmp_path / "run")]) == 2
    assert f"--limit: no stage of {path} takes a param 'limit'" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()  # refused before anything started
