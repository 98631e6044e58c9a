"""The one way a stage's context is built, for a supervised process and for LocalPipeline alike."""

from __future__ import annotations

import logging
from pathlib import Path

from pipeline.checks import Resolved
from pipeline.graph import Graph
from pipeline.stage import Stage, StageContext


def make_context(graph: Graph, stage: str, resolved: Resolved, run: str, run_dir: Path | None) -> StageContext:
    d = graph.stages[stage]
    return StageContext(
        name=stage, run=run, params=resolved.params, clock=graph.clock, rate_hz=d.rate_hz, budget_ms=d.budget_ms,
        reads={p: graph.channels[c].message_spec() for p, c in d.reads.items()},
        writes={p: graph.channels[c].message_spec() for p, c in d.writes.items()},
        threads=d.thread_count, log=logging.getLogger(f"rtnav.{stage}"), run_dir=run_dir, dims=dict(resolved.dims),
        channels={**d.reads, **d.writes}, seed=graph.seed)


def set_up(resolved: Resolved, ctx: StageContext) -> Stage:
    """A new instance of the stage with its context set, then its `setup` run."""
    stage = resolved.cls()
    stage.ctx = ctx
    stage.setup(ctx)
    return stage
