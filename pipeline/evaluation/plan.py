"""The plan of an eval: for each agent and mode a cell, its episodes, and the graph hash that says
which earlier results are still this cell's.

An agent is `NAME=GRAPH`, or `NAME:MODE[,MODE]=GRAPH` for an agent that has only those modes (RTNav
is built for time that runs: `rtnav:real=profiles/rtnav.yaml`; its sync cell is printed "-"). A
mode is `sync` (the world waits for each action: `pipeline run --clock sync`) or `real` (time runs:
`--clock real` on this machine's wall clock, `--clock lockstep` in virtual time). A cell's graph
hash is the sha256 of its resolved graph as it runs (the file, what it extends, every `--set`, the
episode file, the seeds, the clock), without the per-run episode window (`first`, `stride`, `limit`).
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from pipeline.checks import resolve_graph
from pipeline.errors import UserError
from pipeline.graph import Graph, load_graph
from pipeline.impl import ImplError, resolve_impl

MODES = ("sync", "real")
CLOCKS = ("lockstep", "wall")
AGENT = re.compile(r"^(?P<name>[A-Za-z][A-Za-z0-9_-]{0,47})(?::(?P<modes>[a-z,]+))?=(?P<graph>.+)$")
WINDOW = ("first", "stride", "limit")  # the episode window the eval sets per run


@dataclass(frozen=True)
class AgentSpec:
    name: str
    graph: str
    modes: tuple[str, ...] | None = None  # None: every mode of the eval


@dataclass(frozen=True)
class EpisodeRef:
    index: int  # in the episode file
    episode_id: str
    scene_id: str

    @property
    def key(self) -> tuple[str, str]:
        return self.scene_id, self.episode_id


@dataclass
class Cell:
    """One agent in one mode: the runs under `folder` (OUT/NAME/MODE)."""

    agent: str
    mode: str
    graph: str
    clock: str  # what `pipeline run --clock` gets
    sets: list[str]  # the eval's --set, the episode file and the seeds, on this agent's graph
    graph_hash: str
    seed: int | None
    episodes_file: str
    episodes: list[EpisodeRef]
    stride: int
    takers: list[str]  # the stages that take the episode params (`first`, `stride`, `limit`)
    folder: Path = field(default_factory=Path)
    sweep: dict[str, str] | None = None  # a sweep's point: its agent, field and value (pipeline.evaluation.sweep)

    def marker(self) -> dict[str, Any]:
        """What a run of this cell records beside its folder (and what a rerun compares)."""
        return {"agent": self.agent, "mode": self.mode, "clock": self.clock, "graph": self.graph,
                "graph_hash": self.graph_hash, "seed": self.seed, "episodes_file": self.episodes_file,
                **({"sweep": self.sweep} if self.sweep else {})}


def parse_agent(text: str) -> AgentSpec:
    m = AGENT.match(text)
    if m is None:
        raise UserError(f"--agent {text}: expected NAME=GRAPH or NAME:MODE[,MODE]=GRAPH, e.g. "
                        "rtnav:real=profiles/rtnav.yaml")
    modes = None
    if m["modes"]:
        modes = parse_modes(m["modes"], f"--agent {text}")
    if not Path(m["graph"]).is_file():
        raise UserError(f"--agent {text}: {m['graph']}: no such graph file")
    return AgentSpec(m["name"], m["graph"], modes)


def parse_modes(text: str, where: str = "--modes") -> tuple[str, ...]:
    modes = tuple(dict.fromkeys(s.strip() for s in text.split(",") if s.strip()))
    bad = [s for s in modes if s not in MODES]
    if bad or not modes:
        raise UserError(f"{where}: {','.join(bad) or text!r}: expected modes from {', '.join(MODES)}")
    return modes


def run_clock(mode: str, clock: str) -> str:
    """`pipeline run --clock` for a mode: sync waits for the agent; real runs on the wall or lockstep clock."""
    if mode == "sync":
        return "sync"
    return "lockstep" if clock == "lockstep" else "real"


def graph_hash(graph: Graph) -> str:
    doc = json.dumps(graph.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(doc.encode()).hexdigest()[:16]


def params_model(impl: str) -> type[BaseModel] | None:
    try:
        return resolve_impl(impl).Params
    except ImplError:
        return None  # the graph check (`pipeline run`) names the bad impl


def takers(graph: Graph, param: str) -> list[str]:
    """The stages whose params have a field `param`."""
    return [n for n, d in graph.stages.items() if (m := params_model(d.impl)) is not None and param in m.model_fields]


def seed_sets(graph: Graph, seed: int) -> list[str]:
    """`--set` for every `seed` field of a stage's params or of a config it chose (a backend's)."""
    out = []
    for name, decl in graph.stages.items():
        model = params_model(decl.impl)
        if model is None:
            continue
        try:
            params = model.model_validate(decl.params)
        except ValueError:
            continue  # the graph check names it
        if "seed" in type(params).model_fields:
            out.append(f"stages.{name}.params.seed={seed}")
        for fname in type(params).model_fields:
            value = getattr(params, fname)
            if isinstance(value, BaseModel) and "seed" in type(value).model_fields:
                out.append(f"stages.{name}.params.{fname}.seed={seed}")
    return out


def episode_window(graph: Graph, stage: str, first: int | None, limit: int | None) -> tuple[int, int, int | None]:
    """(first, stride, limit): the graph's, with the eval's --first and --limit over them."""
    p = graph.stages[stage].params
    return (int(p.get("first", 0)) if first is None else first, int(p.get("stride", 1)),
            (None if p.get("limit") is None else int(p["limit"])) if limit is None else limit)


def read_refs(path: str) -> list[EpisodeRef]:
    from stages.sim.episodes import read_episodes

    return [EpisodeRef(i, e.episode_id, e.scene_id) for i, e in enumerate(read_episodes(path))]


def plan_cell(agent: AgentSpec, mode: str, clock: str, episodes_file: str, sets: Sequence[str],
              seed: int | None, first: int | None, limit: int | None, out: Path,
              refs: list[EpisodeRef] | None = None) -> Cell:
    rc = run_clock(mode, clock)
    base = load_graph(agent.graph, list(sets))
    takers_of = takers(base, "episodes")
    if not takers_of:
        raise UserError(f"--agent {agent.name}={agent.graph}: no stage takes a param 'episodes'")
    full = [*sets, *(f"stages.{s}.params.episodes={episodes_file}" for s in takers_of)]
    if seed is not None:
        full += seed_sets(base, seed)
    graph = load_graph(agent.graph, full).with_clock(rc)
    resolve_graph(graph, agent.graph)  # a mistake in the graph is one line now, not in every run
    f, stride, lim = episode_window(graph, takers_of[0], first, limit)
    hashed = graph.model_copy(update={"stages": {
        n: d.model_copy(update={"params": {k: v for k, v in d.params.items() if k not in WINDOW}})
        if n in takers_of else d for n, d in graph.stages.items()}})
    chosen = (refs if refs is not None else read_refs(episodes_file))[f::stride]
    if lim is not None:
        chosen = chosen[:lim]
    if not chosen:
        raise UserError(f"--episodes {episodes_file}: no episodes in the window (first {f}, stride {stride}, "
                        f"limit {lim})")
    return Cell(agent.name, mode, agent.graph, rc, full, graph_hash(hashed), seed, episodes_file, chosen, stride,
                takers_of, out / agent.name / mode)
