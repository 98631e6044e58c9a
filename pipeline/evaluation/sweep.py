"""`eval --sweep FIELD=V1,V2,...`: every agent at every value of one graph field, and what the
table and the report make of it.

Each value is a point: the agent run as if with `--set FIELD=V`, under its own name `NAME@LEAF=V`
(LEAF the field's last part: `rtnav@fixed_ms=300`), so each point is an ordinary cell with its own
folder (`DIR/NAME@fixed_ms=300/MODE/`), graph hash and resume. `eval.json` records each point's
agent, field and value; the table's `sweeps.FIELD` holds the figures per agent, mode and value.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from pipeline.errors import UserError
from pipeline.evaluation.plan import AgentSpec, Cell, EpisodeRef, plan_cell

FIELD = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z0-9_-]+)*$")
VALUE = re.compile(r"^[A-Za-z0-9_.+-]+$")  # a folder name's part: no '/', ',', spaces, brackets
FIGURES = ("success_rate", "sct", "sct_turn_aware", "spl", "dtg", "completion_s")


@dataclass(frozen=True)
class Sweep:
    field: str
    values: tuple[str, ...]

    @property
    def leaf(self) -> str:
        return self.field.rsplit(".", 1)[-1]

    def point_name(self, agent: str, value: str) -> str:
        return f"{agent}@{self.leaf}={value}"


@dataclass(frozen=True)
class Point:
    """One agent at one value: the agent under its point name, the `--set` that makes it."""

    agent: AgentSpec  # named NAME@LEAF=V
    base: str  # NAME
    field: str
    value: str

    @property
    def set(self) -> str:
        return f"{self.field}={self.value}"

    def meta(self) -> dict[str, str]:
        return {"agent": self.base, "field": self.field, "value": self.value}


def parse_sweep(texts: list[str] | None) -> Sweep | None:
    if not texts:
        return None
    if len(texts) > 1:
        raise UserError(f"--sweep given {len(texts)} times: one field at a time")
    text = texts[0]
    name, eq, rest = text.partition("=")
    values = tuple(dict.fromkeys(v.strip() for v in rest.split(",") if v.strip()))
    if not eq or not FIELD.match(name) or not values:
        raise UserError(f"--sweep {text}: expected FIELD=V1,V2,..., e.g. stages.vlm.latency.fixed_ms=0,300,1000")
    bad = [v for v in values if not VALUE.match(v)]
    if bad:
        raise UserError(f"--sweep {text}: value {bad[0]!r}: expected letters, digits, '.', '_', '+' or '-' (it "
                        "names a folder)")
    return Sweep(name, values)


def expand(agents: list[AgentSpec], sweep: Sweep | None) -> list[Point | AgentSpec]:
    """The agents as they run: each at every value of the sweep, or as given without one."""
    if sweep is None:
        return list(agents)
    return [Point(replace(a, name=sweep.point_name(a.name, v)), a.name, sweep.field, v)
            for a in agents for v in sweep.values]


def plan_cells(agents: list[Point | AgentSpec], modes: Sequence[str], clock: str, episodes_file: str,
               sets: Sequence[str], seed: int | None, first: int | None, limit: int | None, out: Path,
               refs: list[EpisodeRef] | None = None) -> list[Cell]:
    """A cell per agent (or point) and mode it has; a point's cell gets its `--set` after the eval's."""
    cells = []
    for a in agents:
        spec, extra = (a.agent, [a.set]) if isinstance(a, Point) else (a, [])
        for m in modes:
            if spec.modes is None or m in spec.modes:
                c = plan_cell(spec, m, clock, episodes_file, [*sets, *extra], seed, first, limit, out, refs)
                c.sweep = a.meta() if isinstance(a, Point) else None
                cells.append(c)
    return cells


def _order(values: list[str]) -> list[str]:
    """Numbers by value, otherwise as given."""
    try:
        return sorted(values, key=float)
    except ValueError:
        return values


def sweep_section(points: dict[str, dict[str, Any]], agents: dict[str, Any]) -> dict[str, Any]:
    """table.json's `sweeps`: per field, its values and per agent and mode the figures at each value.

    points: cell name -> {agent, field, value} (eval.json's `sweep` of a point); agents: the
    table's `agents` section (figures per cell name and mode)."""
    out: dict[str, Any] = {}
    for name, p in points.items():
        if name not in agents:
            continue  # a point with no run folder yet
        s = out.setdefault(p["field"], {"label": p["field"].rsplit(".", 1)[-1], "values": [], "agents": {}})
        if p["value"] not in s["values"]:
            s["values"].append(p["value"])
        by_mode = s["agents"].setdefault(p["agent"], {})
        for mode, fig in agents[name].items():
            if mode == "real_minus_sync" or fig is None:  # None: a mode the agent has not
                continue
            by_mode.setdefault(mode, []).append({"value": p["value"], "cell": name, "episodes": fig["episodes"],
                                                 **{k: fig[k] for k in FIGURES}})
        diff = agents[name].get("real_minus_sync")
        if diff is not None:
            by_mode.setdefault("real_minus_sync", []).append({"value": p["value"], "cell": name,
                                                              "episodes": diff["episodes"],
                                                              "sr_diff": diff["sr_diff"], "sct_diff": diff["sct_diff"]})
    for s in out.values():
        s["values"] = _order(s["values"])
        rank = {v: i for i, v in enumerate(s["values"])}
        for by_mode in s["agents"].values():
            for entries in by_mode.values():
                entries.sort(key=lambda e: rank[e["value"]])
    return out
