"""`run --record`, `run --view` and `replay`: what `pipeline/cli.py` calls (the work is here)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from pipeline.errors import UserError
from pipeline.graph import Graph


def add_run_flags(run: argparse.ArgumentParser) -> None:
    """The flags `run` (and `replay`) take for recording and viewing."""
    run.add_argument("--record", metavar="CH1,CH2", help="record these channels to RUN/run.mcap (Foxglove schemas, "
                                                         "and raw for replay)")
    run.add_argument("--view", nargs="?", const="", metavar="FILE.rrd",
                     help="serve the live view to the Foxglove app on 127.0.0.1 (--view-port), or with FILE.rrd "
                          "save a Rerun recording")
    run.add_argument("--view-port", type=int, default=8765, help="the live view's WebSocket port (default 8765)")


def parse_speed(value: str) -> Any:
    if value in ("recorded", "fast"):
        return value
    try:
        factor = float(value)
    except ValueError:
        factor = -1.0
    if not factor > 0 or factor == float("inf"):
        raise UserError(f"--speed {value}: expected recorded, fast or a positive factor (2: twice as fast)")
    return factor


def extend_graph(graph: Graph, args: argparse.Namespace) -> Graph:
    """The graph with the replay (`replay`), the live view (`--view`) and the recorder (`--record`) in it."""
    from stages.record import transform

    if getattr(args, "recording", None):
        graph = transform.without_stages(graph, args.without, args.graph)
        graph = transform.with_replay(graph, args.recording, args.graph, parse_speed(args.speed), args.channels)
    if getattr(args, "view", None) is not None:
        from stages.record.view_transform import add_viewer

        graph = add_viewer(graph, args.graph, args.view, args.view_port)
    if getattr(args, "record", None):
        graph = transform.add_recorder(graph, args.record, args.graph)
    return graph


def add_replay_command(sub: Any, run: Callable[[argparse.Namespace], int]) -> None:
    """`replay RUN/run.mcap GRAPH [--speed recorded|fast|N] [--channels CH,..]`: `run` with a replay stage in place
    of the recorded channels' writers."""
    r = sub.add_parser("replay", help="run a graph fed from a recording (RUN/run.mcap) instead of its writers")
    r.add_argument("recording", help="an MCAP file written by run --record")
    r.add_argument("graph")
    r.add_argument("--speed", default="recorded", help="recorded (the recorded timing, the default), fast (one "
                                                       "message per channel per step), or a factor (2: twice as fast)")
    r.add_argument("--channels", metavar="CH1,CH2", help="replay only these recorded channels (default: every "
                                                         "recorded channel the graph has)")
    r.add_argument("--without", metavar="S1,S2", help="leave these stages out (a reader of a channel whose writer the "
                                                      "replay removes)")
    r.add_argument("--out", help="run folder (default: a new folder under runs/)")
    r.add_argument("--duration", type=float, help="seconds to run, virtual under lockstep (default: until the "
                                                   "recording ends)")
    r.add_argument("--clock", choices=["real", "sync", "lockstep"], help="override the graph's clock (lockstep: the "
                                                                         "recording paced in virtual time)")
    r.add_argument("--in-process", action="store_true", help="lockstep: every stage in this one process")
    r.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a field of the graph")
    r.add_argument("--quiet", action="store_true", help="no progress line")
    add_run_flags(r)
    r.set_defaults(fn=run, seed=None, latency_from=None, episodes=None, limit=None)
