"""`python -m pipeline eval` and `python -m pipeline report`: their arguments and what they do.

    python -m pipeline eval --agent NAME[:MODES]=GRAPH [--agent ...] --episodes FILE [--modes sync,real]
        [--clock lockstep|wall] [--first K] [--limit N] [--seed S] [--set FIELD=VALUE ...] [--out DIR]
        [--workers N] [--chunk K] [--sweep FIELD=V1,V2,...] [--ray ADDRESS]
    python -m pipeline report DIR [DIR ...] [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from pipeline.errors import UserError
from pipeline.evaluation.plan import CLOCKS, AgentSpec, Cell
from pipeline.evaluation.sweep import Point
from pipeline.interrupt import sigterm_as_interrupt

DEFAULT_OUT = "runs/eval"


def add_commands(sub: Any) -> None:
    """Register `eval` and `report` on the CLI's subparsers."""
    e = sub.add_parser("eval", help="run agents over episodes in sync and real mode; table.json, report.md")
    e.add_argument("--agent", action="append", required=True, metavar="NAME[:MODES]=GRAPH",
                   help="an agent and its graph file (repeatable); NAME:real=GRAPH: only in real mode (printed "
                        "'-' in sync)")
    e.add_argument("--episodes", required=True, help="the episode file")
    e.add_argument("--modes", default="sync,real", help="sync, real or both (default sync,real)")
    e.add_argument("--clock", choices=list(CLOCKS), default="lockstep",
                   help="real mode's clock: lockstep (virtual time, the default) or wall")
    e.add_argument("--first", type=int, help="start at this episode of the file (0-based)")
    e.add_argument("--limit", type=int, help="at most this many episodes")
    e.add_argument("--seed", type=int, help="set on every seed param of the graphs (stand-ins' noise); the "
                                            "bootstrap's too (default: the graphs' own seeds, bootstrap 0)")
    e.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a field of every agent's graph (repeatable)")
    e.add_argument("--out", default=DEFAULT_OUT, help=f"the eval folder (default {DEFAULT_OUT}); a rerun into it "
                                                      "resumes")
    e.add_argument("--workers", type=int, default=1, help="episodes at once (sync and lockstep; real on the "
                                                          "wall clock runs one at a time)")
    e.add_argument("--chunk", type=int, default=1, help="episodes per `pipeline run` (default 1: a run's setup "
                                                        "is paid per episode, a resume loses nothing)")
    e.add_argument("--sweep", action="append", metavar="FIELD=V1,V2,...",
                   help="run every agent at each value of a graph field (as --set FIELD=V), each as NAME@LEAF=V, "
                        "e.g. stages.vlm.latency.fixed_ms=0,300,1000,3000")
    e.add_argument("--ray", metavar="ADDRESS", help="run the episodes as Ray tasks on the cluster at ADDRESS "
                                                   "(HOST:PORT of its head; pip install '.[ray]'); --workers is then "
                                                   "the cluster's CPUs")
    e.set_defaults(fn=cmd_eval)
    r = sub.add_parser("report", help="rebuild table.json, report.md and the plots from eval folders")
    r.add_argument("dirs", nargs="+", metavar="DIR")
    r.add_argument("--out", help="where to write (default: DIR when there is one; required for several)")
    r.add_argument("--seed", type=int, default=None, help="the bootstrap's seed (default: the eval's)")
    r.set_defaults(fn=cmd_report)


def episode_pictures(run_dir: Path) -> None:
    """`pipeline run`'s top-down picture of each episode (pipeline.evaluation.pictures), imported when drawn."""
    from pipeline.evaluation.pictures import run_pictures

    run_pictures(run_dir)


def _check_counts(args: argparse.Namespace) -> None:
    for flag, low in (("first", 0), ("limit", 1), ("workers", 1), ("chunk", 1)):
        v = getattr(args, flag)
        if v is not None and v < low:
            raise UserError(f"--{flag} {v}: expected at least {low}")
    if not Path(args.episodes).is_file():
        raise UserError(f"--episodes {args.episodes}: no such file")


def cmd_eval(args: argparse.Namespace) -> int:
    """`kill PID` (SIGTERM) stops an eval as Ctrl-C does, at any point: a scripted eval started in the
    background has SIGINT ignored."""
    with sigterm_as_interrupt():
        return _eval(args)


def _eval(args: argparse.Namespace) -> int:
    from pipeline.evaluation.execute import run_plan
    from pipeline.evaluation.pictures import gather_pictures
    from pipeline.evaluation.plan import parse_agent, parse_modes, read_refs
    from pipeline.evaluation.report import write_report
    from pipeline.evaluation.sweep import expand, parse_sweep, plan_cells
    from pipeline.runfolder import write_json

    _check_counts(args)
    clock = args.clock or "lockstep"
    given = [parse_agent(a) for a in args.agent]
    dup = next((a.name for i, a in enumerate(given) if a.name in [b.name for b in given[:i]]), None)
    if dup:
        raise UserError(f"--agent {dup}: named twice")
    agents = expand(given, parse_sweep(args.sweep))
    modes = parse_modes(args.modes)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    cells = plan_cells(agents, modes, clock, args.episodes, args.set, args.seed, args.first, args.limit, out,
                       read_refs(args.episodes))
    if not cells:
        raise UserError(f"--modes {args.modes}: no agent has any of these modes")
    if args.ray and args.workers > 1:
        print(f"note: --workers {args.workers} is ignored with --ray: the cluster's CPUs decide how many run at once")
    elif args.workers > 1 and clock == "wall" and "real" in modes:
        print(f"note: --workers {args.workers} applies to sync runs; real mode on the wall clock runs one episode "
              "at a time (episodes sharing the CPUs would slow each other's world)")
    if args.ray:
        from pipeline.evaluation.ray_runner import check_address

        check_address(args.ray)  # before the folder is touched
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "eval.json", _eval_meta(args, out, agents, modes, clock, cells))
    for c in cells:
        print(f"{c.agent} {c.mode}: {len(c.episodes)} episodes, {c.graph} --clock {c.clock}, graph hash "
              f"{c.graph_hash}", flush=True)
    say = lambda s: print(s, flush=True)  # noqa: E731
    try:
        if args.ray:
            from pipeline.evaluation.ray_runner import run_plan_ray

            failed = run_plan_ray(cells, args.chunk, say, args.ray)
        else:
            failed = run_plan(cells, args.workers, args.chunk, say)
    except KeyboardInterrupt:
        print(f"interrupted: rerun the same command to complete {out} (finished episodes are kept)",
              file=sys.stderr)
        return 130
    paths = write_report([out], out, args.seed if args.seed is not None else 0)
    print(f"table: {paths['table']}\nreport: {paths['report']}")
    pictures = sum(gather_pictures(c.folder) for c in cells)
    print(f"episode pictures: {pictures} in {out}/NAME/MODE/episodes/")
    if failed:
        print(f"error: {len(failed)} runs did not finish (see their .log); rerun to retry them", file=sys.stderr)
        return 1
    return 0


def _eval_meta(args: argparse.Namespace, out: Path, agents: list[AgentSpec | Point], modes: tuple[str, ...], clock: str,
               cells: list[Cell]) -> dict[str, Any]:
    """eval.json: what ran, where, with what; the agents of earlier evals into the folder are kept."""
    from pipeline.evaluation.provenance import provenance
    from pipeline.evaluation.records import read_json_or_none

    old = read_json_or_none(out / "eval.json") or {}
    command = ["python", "-m", "pipeline", *sys.argv[1:]] if sys.argv[0].endswith("__main__.py") else sys.argv
    declared = {}
    for a in agents:
        spec = a.agent if isinstance(a, Point) else a  # a sweep's point: its agent under the point's name
        declared[spec.name] = {"graph": spec.graph, "modes": list(spec.modes or modes),
                               "graph_hash": {c.mode: c.graph_hash for c in cells if c.agent == spec.name},
                               # the window the table counts: a folder may hold runs of a wider earlier one
                               "episodes": {c.mode: [list(e.key) for e in c.episodes] for c in cells
                                            if c.agent == spec.name},
                               **({"sweep": a.meta()} if isinstance(a, Point) else {})}
    return {"command": command, "episodes_file": args.episodes, "modes": list(modes), "clock": clock,
            "sweep": args.sweep[0] if args.sweep else None,
            "seed": args.seed, "started": time.time(), **provenance(),
            "agents": {**old.get("agents", {}), **declared}}


def cmd_report(args: argparse.Namespace) -> int:
    from pipeline.evaluation.records import read_json_or_none
    from pipeline.evaluation.report import write_report

    dirs = [Path(d) for d in args.dirs]
    for d in dirs:
        if not d.is_dir():
            raise UserError(f"report: {d}: no such folder")
    if args.out is None and len(dirs) > 1:
        raise UserError("report: several folders: give --out FOLDER for the report of them side by side")
    out = Path(args.out) if args.out else dirs[0]
    seed = args.seed
    if seed is None:
        seed = (read_json_or_none(dirs[0] / "eval.json") or {}).get("seed") or 0
    paths = write_report(dirs, out, seed)
    print(f"table: {paths['table']}\nreport: {paths['report']}")
    return 0
