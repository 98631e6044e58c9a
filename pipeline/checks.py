"""Cross-checks of a graph beyond its schema: writers and readers, triggers, implementations."""

from __future__ import annotations

import os

from pipeline.errors import GraphError
from pipeline.graph import Graph
from pipeline.impl import ImplError, resolve_impl, validate_params
from pipeline.stage import Stage


def check_graph(graph: Graph, file: str) -> dict[str, type[Stage]]:
    """Every read has exactly one writer, triggers form no cycle, impls exist and accept their params.

    Returns the resolved implementation class of each stage.
    """
    names = ", ".join(graph.channels) or "none"
    writers: dict[str, str] = {}
    for stage, d in graph.stages.items():
        for field in ("reads", "writes"):
            for i, ch in enumerate(getattr(d, field)):
                if ch not in graph.channels:
                    raise GraphError(file, f"stages.{stage}.{field}[{i}]",
                                     f"unknown channel {ch!r} (channels: {names})")
        for ch in d.writes:
            if ch in writers:
                raise GraphError(file, f"stages.{stage}.writes",
                                 f"channel {ch!r} is already written by stage {writers[ch]!r}; "
                                 "a channel has exactly one writer")
            writers[ch] = stage
        if d.trigger is not None and d.trigger not in d.reads:
            raise GraphError(file, f"stages.{stage}.trigger",
                             f"{d.trigger!r} must be one of the stage's reads {d.reads}")
        for field in ("reads", "writes"):
            names_ = getattr(d, field)
            dup = next((c for i, c in enumerate(names_) if c in names_[:i]), None)
            if dup is not None:
                raise GraphError(file, f"stages.{stage}.{field}", f"channel {dup!r} is listed twice")
        own = next((c for c in d.reads if c in d.writes), None)
        if own is not None:
            raise GraphError(file, f"stages.{stage}.reads", f"the stage reads its own output {own!r}")
        usable = sorted(os.sched_getaffinity(0))
        for i, c in enumerate(d.cpu or []):
            if c not in usable:
                raise GraphError(file, f"stages.{stage}.cpu[{i}]", f"CPU {c} does not exist or is not "
                                 f"available here (usable CPUs: {', '.join(map(str, usable))})")
    for stage, d in graph.stages.items():
        for i, ch in enumerate(d.reads):
            if ch not in writers:
                raise GraphError(file, f"stages.{stage}.reads[{i}]", f"channel {ch!r} has no writer")
    for ch, cd in graph.channels.items():
        readers = [s for s, d in graph.stages.items() if ch in d.reads]
        if len(readers) + 1 > cd.max_readers:  # one spare entry for a stage being hot-swapped
            raise GraphError(file, f"channels.{ch}.max_readers", f"{len(readers)} stages read it; expected at "
                             f"least {len(readers) + 1} (one spare for a hot swap)")
    _check_trigger_cycles(graph, writers, file)
    impls = {}
    for stage, d in graph.stages.items():
        try:
            cls = resolve_impl(d.impl)
        except ImplError as exc:
            raise GraphError(file, f"stages.{stage}.impl", str(exc)) from None
        try:
            params = validate_params(cls, d.params)
        except ImplError as exc:
            raise GraphError(file, f"stages.{stage}.params" + (f".{exc.subpath}" if exc.subpath else ""),
                             str(exc)) from None
        try:
            cls.check_channels({c: graph.channels[c].message_spec() for c in d.reads},
                               {c: graph.channels[c].message_spec() for c in d.writes}, params)
        except ValueError as exc:
            raise GraphError(file, f"stages.{stage}", str(exc)) from None
        impls[stage] = cls
    return impls


def _check_trigger_cycles(graph: Graph, writers: dict[str, str], file: str) -> None:
    """A cycle of stages each triggered by the one before never starts: refuse it."""
    upstream = {s: writers[d.trigger] for s, d in graph.stages.items() if d.trigger is not None}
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
    writers = {ch: s for s, d in graph.stages.items() for ch in d.writes}
    order: list[str] = []
    state: dict[str, int] = {}

    def visit(s: str) -> None:
        if state.get(s) == 2:
            return
        if state.get(s) == 1:  # a cycle through slots: any order is as good
            return
        state[s] = 1
        for ch in graph.stages[s].reads:
            if ch in writers and writers[ch] != s:
                visit(writers[ch])
        state[s] = 2
        order.append(s)

    for s in graph.stages:
        visit(s)
    return order
