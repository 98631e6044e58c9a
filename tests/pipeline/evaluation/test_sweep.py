"""`eval --sweep`: the plan (a cell per agent, value and mode, each its own folder and hash), the
table's `sweeps` section and the report's section with its PNG, from hand-made folders."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from PIL import Image

from pipeline.errors import UserError
from pipeline.evaluation.plan import AgentSpec
from pipeline.evaluation.report import write_report
from pipeline.evaluation.sweep import Point, expand, parse_sweep, plan_cells
from tests.pipeline.evaluation.builders import cell, graph_file, refs, row, write_eval, write_run

FIELD = "stages.sim.params.seed"


def test_parse_sweep() -> None:
    s = parse_sweep([f"{FIELD}=3000,0,300,0"])
    assert s is not None and s.values == ("3000", "0", "300") and s.leaf == "seed"
    assert s.point_name("rtnav", "300") == "rtnav@seed=300"
    assert parse_sweep(None) is None
    for bad, msg in ((["x"], "expected FIELD=V1,V2"), ([f"{FIELD}="], "expected FIELD=V1,V2"),
                     ([f"{FIELD}=1,a/b"], "value 'a/b'"), ([f"{FIELD}=1", f"{FIELD}=2"], "one field at a time")):
        with pytest.raises(UserError, match=msg):
            parse_sweep(bad)


def test_plan_one_cell_per_agent_value_and_mode(tmp_path: Path) -> None:
    g = str(graph_file(tmp_path))
    agents = expand([AgentSpec("seq", g), AgentSpec("rt", g, ("real",))], parse_sweep([f"{FIELD}=1,2"]))
    assert [a.agent.name for a in agents if isinstance(a, Point)] == ["seq@seed=1", "seq@seed=2", "rt@seed=1",
                                                                      "rt@seed=2"]
    cells = plan_cells(agents, ("sync", "real"), "lockstep", "e.json.gz", ["stages.sim.params.limit=3"], None, None,
                       None, tmp_path, refs(10))
    assert [(c.agent, c.mode) for c in cells] == [("seq@seed=1", "sync"), ("seq@seed=1", "real"),
                                                  ("seq@seed=2", "sync"), ("seq@seed=2", "real"),
                                                  ("rt@seed=1", "real"), ("rt@seed=2", "real")]
    c = cells[1]
    assert c.folder == tmp_path / "seq@seed=1" / "real" and c.clock == "lockstep"
    assert c.sets[:2] == ["stages.sim.params.limit=3", f"{FIELD}=1"]  # the eval's --set, then the point's
    assert c.marker()["sweep"] == {"agent": "seq", "field": FIELD, "value": "1"}
    assert len({x.graph_hash for x in cells}) == 4  # the value is in the hash (the mode too), the name is not
    assert cells[1].graph_hash == cells[4].graph_hash  # same graph, value and mode: same hash
    assert expand([AgentSpec("seq", g)], None) == [AgentSpec("seq", g)]
    with pytest.raises(UserError, match=r"stages\.sim\.params\.nope"):  # a bad field: one line naming it
        plan_cells(expand([AgentSpec("seq", g)], parse_sweep(["stages.sim.params.nope=1"])), ("real",), "wall",
                   "e.json.gz", [], None, None, None, tmp_path, refs(4))


def _sweep_eval(out: Path) -> None:
    """seq at 0, 300 and 3000 ms (sync and real, SR falling with the latency in real) and rt real-only."""
    write_eval(out, {}, modes=("sync", "real"))
    meta = json.loads((out / "eval.json").read_text())
    for agent, modes, values in (("seq", ("sync", "real"), ("0", "300", "3000")), ("rt", ("real",), ("300", "0"))):
        for v in values:
            name = f"{agent}@fixed_ms={v}"
            meta["agents"][name] = {"graph": "g.yaml", "modes": list(modes),
                                    "sweep": {"agent": agent, "field": "stages.vlm.latency.fixed_ms", "value": v}}
            wins = {"0": 4, "300": 3, "3000": 1}[v]
            for m in modes:
                k = 4 if m == "sync" else wins
                write_run(cell(out, name, m), "r0000", [row(i, success=i < k, sct=0.5 if i < k else 0.0)
                                                        for i in range(4)])
    (out / "eval.json").write_text(json.dumps(meta))


def test_table_and_report_sweep(tmp_path: Path) -> None:
    _sweep_eval(tmp_path)
    paths = write_report([tmp_path], tmp_path, seed=0)
    t = json.loads(paths["table"].read_text())
    s = t["sweeps"]["stages.vlm.latency.fixed_ms"]
    assert s["label"] == "fixed_ms" and s["values"] == ["0", "300", "3000"]  # numbers by value
    real = s["agents"]["seq"]["real"]
    assert [e["value"] for e in real] == ["0", "300", "3000"]
    assert [e["success_rate"]["value"] for e in real] == [1.0, 0.75, 0.25]
    assert [e["sct"]["value"] for e in real] == [0.5, 0.375, 0.125] and real[1]["cell"] == "seq@fixed_ms=300"
    assert [e["success_rate"]["value"] for e in s["agents"]["seq"]["sync"]] == [1.0, 1.0, 1.0]
    drop = s["agents"]["seq"]["real_minus_sync"]
    assert [d["sr_diff"]["value"] for d in drop] == pytest.approx([0.0, -0.25, -0.75])
    assert [e["value"] for e in s["agents"]["rt"]["real"]] == ["0", "300"]
    assert "sync" not in s["agents"]["rt"]  # real-only: no sync entries
    md = paths["report"].read_text()
    assert "## SR and SCT against `stages.vlm.latency.fixed_ms`" in md
    line = next(x for x in md.splitlines() if x.startswith("| seq | 3000 |")).split(" | ")
    assert line[2:4] == ["4", "4"] and line[5].startswith("25.0 (") and line[-2].startswith("-75.0")
    assert "![SR and SCT against fixed_ms](sweep_fixed_ms.png)" in md
    with Image.open(tmp_path / "sweep_fixed_ms.png") as im:
        assert im.size == (1100, 700)  # two columns: sync and real side by side
    assert json.loads((tmp_path / "sweep_fixed_ms.json").read_text()) == s
