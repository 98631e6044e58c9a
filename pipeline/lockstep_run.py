"""`python -m pipeline run GRAPH --clock lockstep`: the run folder of a lockstep run.

It writes what a supervised run writes (graph.yaml, run.json, summary.json, profile.json,
trace.json, episodes.jsonl and the stages' own files) plus `lockstep.json`: the seed, each stage's
latency model, a digest chain per stage over everything it published, virtual and wall seconds
and the real-time factor. `trace.json` holds the spans on the virtual timeline (episodes back to
back) with each step's wall time in its args.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pipeline.checks import Resolved, resolve_graph
from pipeline.context import make_context, set_up
from pipeline.errors import UserError
from pipeline.graph import Graph
from pipeline.interrupt import sigterm_as_interrupt
from pipeline.latency import Empirical, LatencyModel, LatencySpec
from pipeline.lockstep import (
    ORIGIN_NS,
    EpisodeSource,
    Lane,
    Schedule,
    Segment,
    StageFailed,
    StageRecord,
    VirtualClock,
    empty_spans,
)
from pipeline.lockstep_procs import StageProcesses
from pipeline.profile import chrome_trace, stage_profile
from pipeline.progress import ProgressLine
from pipeline.results import merge_records, merge_results
from pipeline.runfolder import run_id_for, write_json
from pipeline.stage import Stage
from shm import sweep_stale

PROGRESS_EVERY_S = 0.5
log = logging.getLogger("rtnav.lockstep")


def latency_models(graph: Graph, impls: dict[str, Resolved], latency_from: str | None) -> dict[str, LatencyModel]:
    """Each stage's model. With `--latency-from RUN`: that run's step times of the stage, for every stage
    (the graph's models and the sim's 0 included: a replay of what that run measured; a VLM its
    per-kind fit when the run has one). Otherwise its own `latency:`, else the class's
    `lockstep_latency_ms` (the sim: 0), else its measured wall time."""
    models = {}
    for name, d in graph.stages.items():
        spec = d.latency
        cls = impls[name].cls
        if latency_from is not None:
            fit = cls.latency_from_run(Path(latency_from), name) if cls.own_latency else None
            spec = fit or (spec if cls.own_latency else LatencySpec(empirical=Empirical(run=latency_from)))
        elif spec is None and cls.lockstep_latency_ms is not None:
            spec = LatencySpec(fixed_ms=cls.lockstep_latency_ms)
        models[name] = LatencyModel(spec, name, graph.seed)
    return models


def merge_docs(docs: list[dict[str, Any]]) -> dict[str, Any]:
    """One stage's results over episodes (each episode had its own instance): counts summed, mappings merged
    key by key, equal values kept; a figure that differs and cannot be summed (a percentile) becomes None
    (its per-episode values are in episodes.jsonl)."""
    def merge(a: Any, b: Any) -> Any:
        if isinstance(a, bool) or isinstance(b, bool):
            return a if a == b else None
        if isinstance(a, int) and isinstance(b, int):
            return a + b
        if isinstance(a, dict) and isinstance(b, dict):
            return {k: merge(a[k], b[k]) if k in a and k in b else a.get(k, b.get(k)) for k in {**a, **b}}
        return a if a == b else None

    out = dict(docs[0])
    for d in docs[1:]:
        out["fields"] = merge(out.get("fields", {}), d.get("fields", {}))
        out["warnings"] = [*out.get("warnings", []), *(w for w in d.get("warnings", []) if w not in out["warnings"])]
    return out


class LockstepRun:
    def __init__(self, graph: Graph, graph_file: str, run_dir: Path, progress: ProgressLine | None = None,
                 latency_from: str | None = None, duration_s: float | None = None, in_process: bool = False):
        self.graph, self.impls = resolve_graph(graph, graph_file)
        self.graph_file = graph_file
        self.run_dir = run_dir
        self.run_id = run_id_for(run_dir)
        self.progress = progress
        self.latency_from = latency_from
        self.duration_ns = None if duration_s is None else int(duration_s * 1e9)
        check_lockstep(self.impls, graph_file)
        self.models = latency_models(self.graph, self.impls, latency_from)
        self.records = {n: StageRecord() for n in self.graph.stages}
        self.docs: dict[str, list[dict[str, Any]]] = {n: [] for n in self.graph.stages}
        self.drops = dict.fromkeys(self.graph.stages, 0)
        self.stop_reason: str | None = None
        self.gave_up: str | None = None  # the stage whose step raised
        self.episodes: list[dict[str, Any]] = []  # per episode: its key, virtual and wall seconds
        self.stages: InProcess | StageProcesses = (InProcess(self) if in_process else StageProcesses(self))
        self.offset_ns = ORIGIN_NS  # where the next episode starts on the run's timeline
        self.virtual_ns = 0
        self.loop_wall_s = 0.0
        self._progress_at = 0.0

    def run(self) -> dict[str, Any]:
        sweep_stale()
        (self.run_dir / "graph.yaml").write_text(yaml.safe_dump(self.graph.model_dump(mode="json"), sort_keys=False))
        write_json(self.run_dir / "run.json", {"run": self.run_id, "supervisor_pid": os.getpid(),
                                               "graph": self.graph_file, "clock": "lockstep", "started": time.time()})
        wall0 = time.monotonic()
        setup_s = 0.0
        try:
            with sigterm_as_interrupt():  # SIGTERM ends a lockstep run as Ctrl-C does: channels closed, figures written
                count = self.stages.open()
                setup_s = time.monotonic() - wall0
                for i in range(count):
                    why, finished = self._episode(i)
                    if why == "duration":
                        self.stop_reason = "duration"
                        break
                    if finished and (not self.stages.has_source or i == count - 1):
                        self.stop_reason = f"finished: {finished}"
                    elif why == "idle" and not self.stages.has_source:
                        self.stop_reason = "nothing left to happen"
                self.stop_reason = self.stop_reason or f"{len(self.episodes)} episodes done"
        except KeyboardInterrupt:
            self.stop_reason = "interrupted"
        except StageFailed as exc:  # what was measured is still written; the caller says it failed
            log.error("%s", exc, exc_info=exc.__cause__)
            self.stop_reason, self.gave_up = str(exc), exc.stage
        finally:
            self.stages.close()
        return self._write(time.monotonic() - wall0, setup_s)

    def _episode(self, i: int) -> tuple[str, str | None]:
        """Run the i-th episode (or the one segment of a graph without episodes) to its end."""
        s0 = time.monotonic()
        try:
            lanes, clock, key = self.stages.segment(i)
            setup = time.monotonic() - s0
            sched = Schedule(lanes, clock, self.records, self.offset_ns, key)
            until = None if self.duration_ns is None else ORIGIN_NS + self.duration_ns - self.virtual_ns
            t0 = time.monotonic()

            def done() -> bool:
                if self.progress is not None and time.monotonic() - self._progress_at > PROGRESS_EVERY_S:
                    self._progress_at = time.monotonic()
                    self.progress.poll(self._progress_at)
                return any(ln.running is False or ln.finished for ln in lanes)

            why = sched.run(done, until)
            sched.drain()
            wall = time.monotonic() - t0
            self.loop_wall_s += wall
            span = sched.now - ORIGIN_NS
            self.virtual_ns += span
            self.episodes.append({"episode": key, "virtual_s": round(span / 1e9, 6), "wall_s": round(wall, 3),
                                  "setup_wall_s": round(setup, 3)})
            self.offset_ns += span + 10**6  # the next episode starts 1 ms later on the run's timeline
            finished = next((ln.finished for ln in lanes if ln.finished), None)
        finally:
            docs, drops = self.stages.end_segment()  # the fresh stages' teardown writes their last results
        for name, n in drops.items():
            self.drops[name] += n
        for name, doc in docs.items():
            if doc is not None:
                self.docs[name].append(doc)
        return why, finished

    def _write(self, wall_s: float, setup_s: float) -> dict[str, Any]:
        virtual_ns, loop_wall_s = self.virtual_ns, self.loop_wall_s
        for name, docs in self.docs.items():
            if len(docs) > 1:
                write_json(self.run_dir / "results" / f"{name}.json", merge_docs(docs))
        spans = {n: np.asarray(r.spans, np.int64) if r.spans else empty_spans() for n, r in self.records.items()}
        profile = {"stages": {n: stage_profile(spans[n], d.rate_hz, {"drops": self.drops[n]}, 0)
                              for n, d in self.graph.stages.items()}}
        for n, p in profile["stages"].items():
            p["impl"] = self.graph.stages[n].impl
            p["swaps"], p["ended"], p["trace_drops"] = [], None, 0
            total = p["steps"] + p["missed_ticks"]
            p["missed_ticks_pct"] = round(100 * p["missed_ticks"] / total, 3) if p["target_hz"] and total else None
            walls = np.asarray(self.records[n].wall_ns, float) / 1e6
            p["wall_ms"] = ({"p50": round(float(np.median(walls)), 3), "p95": round(float(np.percentile(walls, 95)), 3)}
                            if walls.size else {"p50": None, "p95": None})
            p["latency_model"] = self.models[n].spec.model_name
        write_json(self.run_dir / "profile.json", profile)
        trace = chrome_trace(spans, ORIGIN_NS)
        walls = {n: iter(r.wall_ns) for n, r in self.records.items()}
        names = {e["tid"]: e["args"]["name"] for e in trace["traceEvents"] if e.get("name") == "thread_name"}
        for e in trace["traceEvents"]:
            if e.get("ph") == "X":
                e["args"]["wall_ms"] = round(next(walls[names[e["tid"]]]) / 1e6, 3)
        write_json(self.run_dir / "trace.json", trace)
        virtual_s = virtual_ns / 1e9
        write_json(self.run_dir / "lockstep.json", {
            "seed": self.graph.seed, "latency_from": self.latency_from,
            "latency": {n: m.describe() for n, m in self.models.items()},
            "digests": {n: {"messages": r.messages, "sha256": r.digest} for n, r in self.records.items()},
            "episodes": self.episodes, "virtual_s": round(virtual_s, 6), "wall_s": round(wall_s, 3),
            "setup_wall_s": round(setup_s, 3), "loop_wall_s": round(loop_wall_s, 3),
            "real_time_factor": round(virtual_s / wall_s, 3) if wall_s > 0 else None})
        merge_records(self.run_dir)
        summary = {**merge_results(self.run_dir), "graph": self.graph_file, "mode": "lockstep",
                   "duration_s": round(wall_s, 3), "virtual_s": round(virtual_s, 3),
                   "real_time_factor": round(virtual_s / wall_s, 3) if wall_s > 0 else None,
                   "startup_s": round(setup_s, 3), "stop_reason": self.stop_reason, "user_error": None,
                   "gave_up": self.gave_up, "supervisor_cpu_pct": None,
                   "stages": {n: {"impl": d.impl, "restarts": 0, "ended": None} for n, d in self.graph.stages.items()}}
        write_json(self.run_dir / "summary.json", summary)
        return summary


class InProcess:
    """Every stage in this process (`--in-process`): the steps run one at a time."""

    def __init__(self, run: LockstepRun):
        self.run = run
        self.src_name: str | None = None
        self.src: Stage | None = None
        self.segment_: Segment | None = None

    @property
    def has_source(self) -> bool:
        return self.src is not None

    def open(self) -> int:
        """Set up the stage that owns the episodes (if any); the number of segments to run."""
        run = self.run
        for name, r in run.impls.items():
            if issubclass(r.cls, EpisodeSource):
                ctx = make_context(run.graph, name, r, run.run_id, run.run_dir)
                ctx.clock_ns, ctx.latency = VirtualClock(), run.models[name]
                self.src_name, self.src = name, set_up(r, ctx)
                break
        return self.src.episode_count() if isinstance(self.src, EpisodeSource) else 1

    def segment(self, i: int) -> tuple[list[Lane], VirtualClock, int | str]:
        run = self.run
        kept = {self.src_name: self.src} if self.src_name is not None and self.src is not None else {}
        self.segment_ = seg = Segment(run.graph, run.impls, f"{run.run_id}-e{i}", run.run_dir, kept, run.models,
                                      run.records)
        key = self.src.start_episode(i) if isinstance(self.src, EpisodeSource) else 0
        return seg.lanes, seg.clock, key

    def end_segment(self) -> tuple[dict[str, dict[str, Any] | None], dict[str, int]]:
        """Each fresh stage's results (its teardown writes them) and each stage's reader drops."""
        seg, self.segment_ = self.segment_, None
        if seg is None:
            return {}, {}
        drops, fresh = seg.drops(), dict(seg.fresh)
        seg.close()
        return {n: st.ctx.results for n, st in fresh.items()}, drops

    def close(self) -> None:
        if self.segment_ is not None:
            self.end_segment()
        if self.src is not None:
            self.src.teardown()


def check_lockstep(impls: dict[str, Resolved], file: str) -> None:
    """Refuse a stage that reads the wall clock (a camera, a ROS bridge): it cannot run in virtual time."""
    for name, r in impls.items():
        why = r.cls.wall_clock_only
        if why:
            raise UserError(f"{file}: stages.{name}: {r.cls.__module__}:{r.cls.__name__} cannot run in lockstep "
                            f"({why})")
