"""`run --view`: the live view's stage added to the graph, reading every channel it can show."""

from __future__ import annotations

from pathlib import Path

from pipeline.checks import resolve_graph
from pipeline.errors import UserError
from pipeline.graph import Graph, StageDecl
from stages.record.convert import RAW
from stages.record.transform import writer_kind

VIEWER = "stages.record.view:Viewer"
VIEW_HZ = 30


def add_viewer(graph: Graph, file: str, rrd: str = "", port: int = 8765) -> Graph:
    """A viewer reading each channel with a conversion that one more reader does not disturb; `rrd`
    (a path ending .rrd) saves a Rerun recording instead of serving the Foxglove app."""
    if rrd and not rrd.endswith(".rrd"):
        raise UserError(f"--view {rrd}: expected nothing (serve the Foxglove app) or a FILE.rrd (a Rerun recording)")
    if not 0 <= port <= 65535:
        raise UserError(f"--view-port {port}: expected a port number (0: any free port)")
    channels = {}
    for ch, decl in graph.channels.items():
        if graph.writer_of(ch) is None or (decl.kind == "ring" and decl.policy == "block"):
            continue
        if sum(ch in d.reads.values() for d in graph.stages.values()) >= decl.max_readers:
            continue
        kind = writer_kind(graph, ch, file)
        if kind != RAW:
            channels[ch] = {"kind": decl.kind, "convert": kind}
    if not channels:
        raise UserError(f"--view: no channel of {file} has a view (images, detections, map, frontiers, goal, path, "
                        "pose)")
    if "viewer" in graph.stages:
        raise UserError("--view: the graph already has a stage named 'viewer'")
    params = {"channels": channels, "port": port, "rrd": str(Path(rrd).resolve()) if rrd else None}
    stage = StageDecl(impl=VIEWER, rate_hz=VIEW_HZ, budget_ms=100, reads={ch: ch for ch in channels}, params=params)
    return resolve_graph(graph.model_copy(update={"stages": {**graph.stages, "viewer": stage}}), file)[0]
