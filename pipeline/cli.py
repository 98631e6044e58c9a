"""Command line of the runtime (contract): run, check, status, swap, stop, profile.

Every user mistake ends in one line on stderr and exit code 2; no traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from pipeline.checks import resolve_graph
from pipeline.control import request
from pipeline.errors import UserError
from pipeline.evaluation.cli import add_commands, episode_pictures
from pipeline.graph import Graph, load_graph
from pipeline.impl import ImplError, resolve_impl
from pipeline.profile import format_table
from pipeline.progress import ProgressLine
from pipeline.results import format_results
from pipeline.runfolder import new_run_dir, read_json, resolve_run
from stages.record.cli import add_replay_command, add_run_flags, extend_graph


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, like every other user error
        raise UserError(f"{self.prog}: {message}")


SHORT_FORMS = (("episodes", "episodes"), ("limit", "limit"))  # run flag -> the param it sets


def short_form_overrides(path: str, args: argparse.Namespace, sets: list[str]) -> list[str]:
    """`--episodes F` and `--limit N`: the same param set on every stage whose params have it."""
    extra = []
    graph = load_graph(path, sets)
    for flag, param in SHORT_FORMS:
        value = getattr(args, flag, None)
        if value is None:
            continue
        takers = [name for name, d in graph.stages.items() if param in _params_of(d.impl)]
        if not takers:
            raise UserError(f"--{flag}: no stage of {path} takes a param {param!r}")
        extra += [f"stages.{name}.params.{param}={value}" for name in takers]
    return extra


def _params_of(impl: str) -> set[str]:
    try:
        return set(resolve_impl(impl).Params.model_fields)
    except ImplError:
        return set()  # the graph check names the bad impl


def load_checked(path: str, clock: str | None = None, sets: list[str] | None = None,
                 args: argparse.Namespace | None = None) -> Graph:
    sets = list(sets or [])
    if args is not None:
        sets += short_form_overrides(path, args, sets)
    graph, _ = resolve_graph(load_graph(path, sets).with_clock(clock), path)
    return graph


def cmd_check(args: argparse.Namespace) -> int:
    graph = load_checked(args.graph, sets=args.set)
    print(f"{args.graph}: ok ({len(graph.stages)} stages, {len(graph.channels)} channels, clock {graph.clock})")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from pipeline.supervisor import Supervisor

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UserError(f"--duration {args.duration:g}: expected a positive number of seconds")
    if args.limit is not None and args.limit < 1:
        raise UserError(f"--limit {args.limit}: expected at least 1 episode")
    if args.episodes is not None and not Path(args.episodes).exists():
        raise UserError(f"--episodes {args.episodes}: no such file")
    sets = [*args.set, *([f"seed={args.seed}"] if args.seed is not None else [])]
    graph = extend_graph(load_checked(args.graph, args.clock, sets, args), args)  # replay, --view, --record
    lockstep = graph.clock == "lockstep"
    if args.latency_from is not None and not lockstep:
        raise UserError("--latency-from: only a lockstep run replays latencies (add --clock lockstep)")
    if lockstep:
        from pipeline.lockstep_run import LockstepRun, check_lockstep

        check_lockstep(resolve_graph(graph, args.graph)[1], args.graph)  # refused before a run folder exists
    run_dir = new_run_dir(args.out)
    print(f"run folder: {run_dir}", flush=True)
    progress = None if args.quiet or not sys.stdout.isatty() else ProgressLine(run_dir, sys.stdout)
    try:
        if lockstep:
            summary = LockstepRun(graph, args.graph, run_dir, progress, args.latency_from, args.duration,
                                  in_process=args.in_process).run()
        else:
            summary = Supervisor(graph, args.graph, run_dir, progress).run(args.duration)
    finally:
        if progress is not None:
            progress.close()
    if summary.get("user_error"):
        raise UserError(summary["user_error"])
    if lockstep:
        print(f"stopped: {summary['stop_reason']} after {summary['virtual_s']:.1f} virtual s in "
              f"{summary['duration_s']:.1f} wall s (real-time factor {summary['real_time_factor']:.2f})")
    else:
        print(f"stopped: {summary['stop_reason']} after {summary['duration_s']:.1f} s; "
              f"supervisor CPU {summary['supervisor_cpu_pct']:.2f}% of one core")
    for name, s in summary["stages"].items():
        if s["ended"] and s["ended"] != "stopped" and not s["ended"].startswith("finished"):
            print(f"stage {name}: {s['ended']}")
    results = format_results(summary)
    if results:
        print(results)
    for line in summary.get("warnings", []):
        print(f"warning: {line}")
    profile = read_json(run_dir / "profile.json")
    print(format_table(profile))
    write_plots(run_dir, profile)
    if summary.get("gave_up") and lockstep:  # a failed step ends a lockstep run
        print(f"error: the run stopped early: {summary['stop_reason']} (the traceback: above, or in the stage's "
              "log under logs/)",
              file=sys.stderr)
        return 1
    if summary.get("gave_up"):  # a stage the graph cannot run without failed for good: the run is partial
        print(f"error: the run stopped early: stage {summary['gave_up']} failed for good (restart.on_give_up: stop)",
              file=sys.stderr)
        return 1
    return 0


def write_plots(run_dir: Path, profile: dict) -> None:
    from pipeline.plots import plot_blind_gaps, plot_timeline

    plot_timeline(read_json(run_dir / "trace.json"), run_dir / "timeline.png")
    plot_blind_gaps(profile, run_dir / "blind_gaps.png")
    episode_pictures(run_dir)  # RUN/episodes/ID.png: the top-down picture of each episode


def cmd_status(args: argparse.Namespace) -> int:
    reply = request(resolve_run(args.run), {"cmd": "status"})
    if not reply.get("ok"):
        raise UserError(reply.get("error", "status failed"))
    reply.pop("ok")
    if args.json:
        print(json.dumps(reply, indent=1))
        return 0
    print(f"run {reply['run']}")
    for name, s in reply["stages"].items():
        hz = f"{s['achieved_hz']:.1f} Hz" if s["achieved_hz"] is not None else "-"
        print(f"  {name:<16} {s['state']:<10} pid {s['pid'] or '-':<8} {hz:>9}  restarts {s['restarts']}  "
              f"{s['impl']}")
    return 0


def cmd_swap(args: argparse.Namespace) -> int:
    reply = request(resolve_run(args.run), {"cmd": "swap", "stage": args.stage, "impl": args.impl},
                    timeout=150)
    if not reply.get("ok"):
        raise UserError(f"swap {args.stage}: {reply.get('error')}")
    gap = f"{reply['gap_ms']:.1f} ms" if reply.get("gap_ms") is not None else "unknown"
    print(f"swapped {args.stage}: {reply['from_impl']} -> {reply['impl']}; setup {reply['setup_s']:.2f} s "
          f"(hidden), output gap {gap}")
    return 0


def cmd_stop(args: argparse.Namespace) -> int:
    reply = request(resolve_run(args.run), {"cmd": "stop"})
    if not reply.get("ok"):
        raise UserError(reply.get("error", "stop failed"))
    print("stopping")
    return 0


def cmd_profile(args: argparse.Namespace) -> int:
    run = resolve_run(args.run)
    profile = read_json(run / "profile.json")
    print(format_table(profile))
    write_plots(run, profile)
    print(f"plots: {run / 'timeline.png'}, {run / 'blind_gaps.png'}")
    return 0


def build_parser() -> Parser:
    p = Parser(prog="python -m pipeline", description="RTNav dataflow runtime")
    sub = p.add_subparsers(dest="verb", required=True, parser_class=Parser)
    r = sub.add_parser("run", help="run a graph file under the supervisor")
    r.add_argument("graph")
    r.add_argument("--out", help="run folder (default: a new folder under runs/)")
    r.add_argument("--duration", type=float, help="seconds to run, virtual under lockstep (default: until stopped)")
    r.add_argument("--clock", choices=["real", "sync", "lockstep"], help="override the graph's clock (lockstep: "
                                                                          "virtual time, latency models per stage)")
    r.add_argument("--seed", type=int, help="short for --set seed=S: keys every random draw")
    r.add_argument("--latency-from", metavar="RUN_DIR", help="lockstep: each stage's latency drawn from the step "
                                                             "times that run measured (its trace.json)")
    r.add_argument("--in-process", action="store_true", help="lockstep: every stage in this one process, one step "
                   "at a time (the check of the multiprocess ordering; no process start-up)")
    r.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a field of the graph, e.g. stages.sim.params.limit=3 (repeatable)")
    r.add_argument("--episodes", help="short for --set stages.S.params.episodes=FILE on each stage S taking it")
    r.add_argument("--limit", type=int, help="short for --set stages.S.params.limit=N on each stage S taking it")
    r.add_argument("--quiet", action="store_true", help="no progress line (there is none either when stdout is not "
                                                        "a terminal)")
    add_run_flags(r)  # --record, --view
    r.set_defaults(fn=cmd_run)
    c = sub.add_parser("check", help="validate a graph file and its implementations")
    c.add_argument("graph")
    c.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a field")
    c.set_defaults(fn=cmd_check)
    s = sub.add_parser("status", help="stages of a running pipeline")
    s.add_argument("run", nargs="?", help="run folder (default: runs/latest)")
    s.add_argument("--json", action="store_true")
    s.set_defaults(fn=cmd_status)
    w = sub.add_parser("swap", help="hot-swap a stage's implementation")
    w.add_argument("run")
    w.add_argument("stage")
    w.add_argument("impl", help="module:Class")
    w.set_defaults(fn=cmd_swap)
    t = sub.add_parser("stop", help="stop a running pipeline")
    t.add_argument("run", nargs="?")
    t.set_defaults(fn=cmd_stop)
    f = sub.add_parser("profile", help="profile table and plots of a run folder")
    f.add_argument("run", nargs="?")
    f.set_defaults(fn=cmd_profile)
    add_commands(sub)  # eval, report
    add_replay_command(sub, cmd_run)
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.fn(args)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
