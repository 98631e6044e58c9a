"""Is the planner's policy the same as at another commit? Run episodes of a graph in one process
(`LocalPipeline`, stages stepped in data order) with the planner's policy shadowed by the policy
module of COMMIT (read with `git show`): both get every view, the run follows the current one, and
the first tick at which their decisions differ (goal, requests, records, queries) is reported.

    python -m tools.shadow_policy --against COMMIT [GRAPH] --episodes FILE [--first K] [--limit N]

A refactor proves itself by "identical on N ticks"; an intended change shows where it starts to
differ. Records are compared without the keys `ignore` names (default: `phase` and `from`, which
a refactor of the phases may legitimately change).
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

from pipeline.graph import load_graph
from pipeline.local import LocalPipeline
from stages.planning.policy import Decision, RtnavPolicy, View


def policy_at(commit: str) -> Any:
    """The policy module of `commit`, loaded under a name of its own."""
    src = subprocess.run(["git", "show", f"{commit}:stages/planning/policy.py"], capture_output=True, text=True,
                         check=True).stdout
    path = Path(tempfile.mkdtemp()) / "policy_at_commit.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("policy_at_commit", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def comparable(d: Any, ignore: set[str]) -> dict[str, Any]:
    return {"goal": d.goal.model_dump(), "queries": d.queries,
            "requests": [asdict(r) for r in d.requests],
            "records": [{k: v for k, v in r.items() if k not in ignore} for r in d.records]}


class Shadowed:
    """Stands in for the planner stage's policy: ticks both, keeps the first difference."""

    def __init__(self, current: RtnavPolicy, other: Any, ignore: set[str]) -> None:
        self.current, self.other, self.ignore = current, other, ignore
        self.ticks = 0
        self.recent: list[dict[str, Any]] = []  # the current policy's last records before a difference
        self.difference: tuple[int, dict[str, Any], dict[str, Any]] | None = None

    def expire(self, now_s: float) -> None:
        self.current.expire(now_s)
        self.other.expire(now_s)

    def tick(self, view: View) -> Decision:
        mine = self.current.tick(view)
        theirs = self.other.tick(self._their_view(view))
        self.ticks += 1
        a, b = comparable(mine, self.ignore), comparable(theirs, self.ignore)
        if self.difference is None and a != b:
            self.difference = (self.ticks, a, b)
        elif self.difference is None:
            self.recent = [*self.recent, *mine.records][-8:]
        return mine

    def _their_view(self, view: View) -> Any:
        return self.other_module.View(**{k: getattr(view, k) for k in view.__dataclass_fields__})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("graph", nargs="?", default="profiles/rtnav-oracle.yaml")
    ap.add_argument("--against", required=True, help="the commit whose policy shadows the current one")
    ap.add_argument("--episodes", required=True)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--limit", type=int, default=1)
    ap.add_argument("--clock", default="sync")
    ap.add_argument("--max-rounds", type=int, default=30000)
    ap.add_argument("--ignore", default="phase,from")
    ap.add_argument("--set", action="append", default=[], dest="overrides")
    args = ap.parse_args(argv)
    module = policy_at(args.against)
    overrides = [f"stages.sim.params.episodes={args.episodes}", f"stages.sim.params.first={args.first}",
                 f"stages.sim.params.limit={args.limit}", *args.overrides]
    graph = load_graph(args.graph, overrides).with_clock(args.clock)
    with tempfile.TemporaryDirectory() as run_dir, LocalPipeline(graph, run_dir=Path(run_dir)) as p:
        planner = p.stages["planner"]
        cfg = planner.policy.cfg
        old_cfg = module.PolicyConfig(**{k: getattr(cfg, k) for k in module.PolicyConfig.__dataclass_fields__})
        shadow = Shadowed(planner.policy, module.RtnavPolicy(old_cfg, planner.policy.ranker),
                          set(args.ignore.split(",")))
        shadow.other_module = module
        planner.policy = shadow
        sim = p.stages["sim"]
        rounds = 0
        while rounds < args.max_rounds and not sim.ctx.finished:
            p.step_all()
            rounds += 1
        ends = [(r.to_json().get("end_reason"), r.to_json().get("success")) for r in sim.results]
    print(f"episodes (end reason, success): {ends}")
    if shadow.difference is None:
        print(f"identical on {shadow.ticks} ticks ({rounds} rounds) against {args.against}")
        return 0
    tick, a, b = shadow.difference
    print(f"first difference at tick {tick} of {shadow.ticks}; the records before it:")
    for rec in shadow.recent:
        print(f"  {rec}")
    for key in a:
        if a[key] != b[key]:
            print(f"  {key}:\n    now:     {a[key]}\n    {args.against}: {b[key]}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
