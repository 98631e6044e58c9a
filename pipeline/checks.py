"""Cross-checks of a graph beyond its schema: writers and readers, triggers, implementations."""

from __future__ import annotations

import os
from dataclasses import dataclass

from pydantic import BaseModel

from pipeline.errors import GraphError
from pipeline.graph import Graph
from pipeline.impl import ImplError, resolve_impl, validate_params
from pipeline.layouts import check_meta_budget, derive_layouts
from pipeline.ports import PortError, check_ports
from pipeline.stage import Stage


@dataclass(frozen=True)
class Resolved:
    """A stage's implementation, its validated params and the shape symbols its channels bound."""

    cls: type[Stage]
    params: BaseModel
    dims: dict[str, int]


def load_stage(graph: Graph, stage: str, file: str, impl: str | None = None) -> tuple[type[Stage], BaseModel]:
    """Import the stage's implementation (or `impl`, for a swap) and validate its params."""
    d = graph.stages[stage]
    try:
        cls = resolve_impl(impl or d.impl)
    except ImplError as exc:
        raise GraphError(file, f"stages.{stage}.impl", str(exc)) from None
    try:
        params = validate_params(cls, d.params)
    except ImplError as exc:
        raise GraphError(file, f"stages.{stage}.params" + (f".{exc.subpath}" if exc.subpath else ""),
                         str(exc)) from None
    return cls, params


def resolve_stage(graph: Graph, stage: str, file: str, impl: str | None = None) -> Resolved:
    """Import the stage's implementation (or `impl`, for a swap), validate its params, and check its
    ports against the channels they are mapped to (the graph's layouts resolved: `resolve_graph`)."""
    return _check_stage(graph, stage, file, *load_stage(graph, stage, file, impl))


def _check_stage(graph: Graph, stage: str, file: str, cls: type[Stage], params: BaseModel) -> Resolved:
    d = graph.stages[stage]
    channels = {c: (graph.channels[c].kind, graph.channels[c].message_spec())
                for c in (*d.reads.values(), *d.writes.values())}
    ports = cls.ports(params)
    try:
        dims = check_ports(cls, ports, d.reads, d.writes, channels, cls.dims(params))
    except PortError as exc:
        raise GraphError(file, f"stages.{stage}.{exc.path}", str(exc)) from None
    check_meta_budget(graph, stage, ports[1], file)
    try:
        cls.check(params)
    except ValueError as exc:
        raise GraphError(file, f"stages.{stage}.params", str(exc)) from None
    return Resolved(cls, params, dims)


def check_graph(graph: Graph, file: str) -> dict[str, Resolved]:
    """Every read has exactly one writer, triggers form no cycle, impls exist, accept their params and
    fit their channels. Returns each stage's resolved implementation."""
    return resolve_graph(graph, file)[1]


def resolve_graph(graph: Graph, file: str) -> tuple[Graph, dict[str, Resolved]]:
    """`check_graph`, and the graph with its channels' layouts filled in from the writers' ports where
    the file leaves them out (`pipeline.layouts`): what channels are created from."""
    names = ", ".join(graph.channels) or "none"
    writers: dict[str, str] = {}
    for stage, d in graph.stages.items():
        for field in ("reads", "writes"):
            for port, ch in getattr(d, field).items():
                if ch not in graph.channels:
                    raise GraphError(file, f"stages.{stage}.{field}.{port}",
                                     f"unknown channel {ch!r} (channels: {names})")
        for port, ch in d.writes.items():
            if ch in writers:
                raise GraphError(file, f"stages.{stage}.writes.{port}",
                                 f"channel {ch!r} is already written by stage {writers[ch]!r}; "
                                 "a channel has exactly one writer")
            writers[ch] = stage
        if d.trigger is not None and d.trigger not in d.reads:
            raise GraphError(file, f"stages.{stage}.trigger",
                             f"{d.trigger!r} must be one of the stage's read ports {list(d.reads)}")
        own = next((c for c in d.reads.values() if c in d.writes.values()), None)
        if own is not None:
            raise GraphError(file, f"stages.{stage}.reads", f"the stage reads its own output {own!r}")
        usable = sorted(os.sched_getaffinity(0))
        for i, c in enumerate(d.cpu or []):
            if c not in usable:
                raise GraphError(file, f"stages.{stage}.cpu[{i}]", f"CPU {c} does not exist or is not "
                                 f"available here (usable CPUs: {', '.join(map(str, usable))})")
    for stage, d in graph.stages.items():
        for port, ch in d.reads.items():
            if ch not in writers:
                raise GraphError(file, f"stages.{stage}.reads.{port}", f"channel {ch!r} has no writer")
    for ch, cd in graph.channels.items():
        readers = [s for s, d in graph.stages.items() for c in d.reads.values() if c == ch]
        if len(readers) + 1 > cd.max_readers:  # one spare entry for a stage being hot-swapped
            raise GraphError(file, f"channels.{ch}.max_readers", f"{len(readers)} ports read it; expected at "
                             f"least {len(readers) + 1} (one spare for a hot swap)")
    _check_trigger_cycles(graph, writers, file)
    loaded = {stage: load_stage(graph, stage, file) for stage in graph.stages}
    graph = derive_layouts(graph, loaded, file)
    return graph, {stage: _check_stage(graph, stage, file, *loaded[stage]) for stage in graph.stages}


def _check_trigger_cycles(graph: Graph, writers: dict[str, str], file: str) -> None:
    """A cycle of stages each triggered by the one before never starts: refuse it."""
    upstream = {s: writers[d.reads[d.trigger]] for s, d in graph.stages.items() if d.trigger is not None}
    for start in upstream:
        seen = [start]
        cur = start
        while cur in upstream:
            cur = upstream[cur]
            if cur == start:
                cycle = " <- ".join([*seen, start])
                raise GraphError(file, f"stages.{start}.trigger",
                                 f"trigger cycle {cycle}: no stage in it runs on a timer")
            if cur in seen:
                break
            seen.append(cur)


def topological_order(graph: Graph) -> list[str]:
    """Stages ordered so that a channel's writer comes before its readers where the graph allows."""
    writers = {ch: s for s, d in graph.stages.items() for ch in d.writes.values()}
    order: list[str] = []
    state: dict[str, int] = {}

    def visit(s: str) -> None:
        if state.get(s) == 2:
            return
        if state.get(s) == 1:  # a cycle through slots: any order is as good
            return
        state[s] = 1
        for ch in graph.stages[s].reads.values():
            if ch in writers and writers[ch] != s:
                visit(writers[ch])
        state[s] = 2
        order.append(s)

    for s in graph.stages:
        visit(s)
    return order
