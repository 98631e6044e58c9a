"""Channel layouts declared once: a channel without arrays (or meta_max) takes them from its writer's port."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from pipeline.checks import resolve_graph
from pipeline.cli import main
from pipeline.errors import GraphError
from pipeline.graph import load_graph, parse_graph
from pipeline.local import LocalPipeline
from pipeline.metasize import worst_case_bytes
from shm import ArraySpec, MessageSpec
from stages.toy.grid import GridMeta
from tests.pipeline.graphs import toy_chain, write_graph


def grid_graph() -> dict[str, Any]:
    """grid (H x W from its params) -> rows (H from the grid's channel); no layout written down."""
    return {"channels": {"grid": {"kind": "slot"}, "sums": {"kind": "slot"}},
            "stages": {"grid": {"impl": "stages.toy:Grid", "rate_hz": 10, "budget_ms": 5, "writes": ["grid"],
                                "params": {"height": 3, "width": 5}},
                       "rows": {"impl": "stages.toy:RowSums", "trigger": "grid", "budget_ms": 5, "reads": ["grid"],
                                "writes": ["sums"]}}}


def specs(doc: dict[str, Any]) -> dict[str, MessageSpec]:
    graph, _ = resolve_graph(parse_graph(doc, "<test>"), "<test>")
    return {name: ch.message_spec() for name, ch in graph.channels.items()}


def test_arrays_come_from_the_writers_port_symbols_from_params_and_channels() -> None:
    got = specs(grid_graph())
    meta_max = worst_case_bytes(GridMeta)
    assert got["grid"] == MessageSpec((ArraySpec("cells", "uint8", (3, 5)),), meta_max=meta_max)  # H, W: params
    assert got["sums"] == MessageSpec((ArraySpec("sums", "int64", (3,)),), meta_max=4096)  # H: the grid channel


def test_a_derived_toy_chain_is_the_declared_one() -> None:
    declared = specs(toy_chain())
    doc = toy_chain()
    for name in ("relayed", "detections"):  # the pass-throughs forward the arrays of their input
        del doc["channels"][name]["arrays"]
    assert specs(doc) == declared


def test_an_optional_group_comes_when_a_reader_requires_it_or_the_file_names_it() -> None:
    assert [a.name for a in specs(grid_graph())["grid"].arrays] == ["cells"]
    doc = grid_graph()
    doc["stages"]["rows"]["params"] = {"labels": True}
    assert [a.name for a in specs(doc)["grid"].arrays] == ["cells", "labels"]
    doc = grid_graph()
    doc["channels"]["grid"]["arrays"] = {"labels": {"dtype": "int32", "shape": [3, 5]}}  # named: the group is in
    assert [a.name for a in specs(doc)["grid"].arrays] == ["cells", "labels"]


def test_a_symbol_bound_by_a_given_array_binds_the_rest() -> None:
    doc = grid_graph()
    doc["channels"]["top"] = {"kind": "slot", "arrays": {"idx": {"dtype": "int64", "shape": [4]}}}
    doc["stages"]["rows"]["writes"] = ["sums", "top"]
    assert specs(doc)["top"].arrays == (ArraySpec("idx", "int64", (4,)),)


def set_channel(name: str, decl: dict[str, Any]) -> Callable[[dict[str, Any]], None]:
    def mutate(doc: dict[str, Any]) -> None:
        doc["channels"][name] = decl
        if name == "top":
            doc["stages"]["rows"]["writes"] = ["sums", "top"]
    return mutate


CASES: list[tuple[str, Callable[[dict[str, Any]], Any], str]] = [
    ("unbound symbol", set_channel("top", {"kind": "slot"}),
     "channels.top.arrays: not declared and stages.rows.writes.top's idx shape [K] has K unbound: declare the arrays "
     "or set the param"),
    ("override mismatch",
     set_channel("grid", {"kind": "slot", "arrays": {"cells": {"dtype": "uint8", "shape": [3, 4]}}}),
     "stages.grid.writes.grid: channel 'grid' array cells is uint8[3, 4], expected uint8[H, W]: does not match (W=5 "
     "from params)"),
    ("unknown array", set_channel("grid", {"kind": "slot", "arrays": {"extra": {"dtype": "uint8", "shape": [1]}}}),
     "stages.grid.writes.grid: channel 'grid' holds arrays the port does not write: extra"),
    ("any arrays",
     lambda d: d["stages"].update(cam={"impl": "stages.toy:FrameSource", "rate_hz": 5, "budget_ms": 5,
                                       "writes": ["frames"]}) or set_channel("frames", {"kind": "slot"})(d),
     "channels.frames.arrays: not declared and stages.cam.writes.frames takes any arrays: declare them"),
    ("meta_max below worst case", set_channel("grid", {"kind": "slot", "meta_max": 16}),
     f"channels.grid.meta_max: 16 bytes is below the worst case of stages.grid.writes.grid's meta (GridMeta): "
     f"{worst_case_bytes(GridMeta)} bytes"),
]


@pytest.mark.parametrize(("label", "mutate", "expected"), CASES, ids=[c[0] for c in CASES])
def test_a_layout_that_does_not_fit_is_one_line(tmp_path: Path, label: str, mutate: Callable, expected: str) -> None:
    doc = grid_graph()
    mutate(doc)
    path = write_graph(tmp_path, doc)
    with pytest.raises(GraphError) as info:
        resolve_graph(load_graph(path), path)
    assert str(info.value) == f"{path}: {expected}"


def test_check_and_local_pipeline_resolve_the_same(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                   run_id: str) -> None:
    path = write_graph(tmp_path, grid_graph())
    assert main(["check", path]) == 0, capsys.readouterr().err
    with LocalPipeline(parse_graph(grid_graph(), "<test>"), run_id) as p:
        p.step_all(rounds=2)
        assert p.channels["sums"].read().arrays["sums"].tolist() == [10, 10, 10]  # 5 cells of 2 a row
        assert p.channels["grid"].read().meta == {"step": 2, "name": "grid"}
