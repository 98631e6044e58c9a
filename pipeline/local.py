"""The single-process twin of the supervisor: the same stage classes and runner, in one process.

`sequential` calls every stage once per round in data order (deterministic: for tests and
debugging with a debugger); `threads` runs each stage's loop in a thread, at its rates.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path
from types import TracebackType

import numpy as np

from pipeline.channels import Channel, attach_readers, attach_writers, close_and_unlink, create_graph_channels
from pipeline.checks import resolve_graph, topological_order
from pipeline.context import make_context, set_up
from pipeline.graph import Graph
from pipeline.profile import stage_profile
from pipeline.runner import StageRunner
from pipeline.stage import Stage
from pipeline.tracing import SpanRecorder

_runs = 0


class LocalPipeline:
    def __init__(self, graph: Graph, run: str | None = None, source: str = "<graph>", run_dir: Path | None = None):
        global _runs
        _runs += 1
        self.graph, impls = resolve_graph(graph, source)  # the layouts the file leaves out, from the ports
        graph = self.graph
        self.run_id = run or f"local{os.getpid()}-{_runs}"
        self.order = topological_order(graph)
        self.channels: dict[str, Channel] = create_graph_channels(self.run_id, graph)
        self.runners: dict[str, StageRunner] = {}
        self.stages: dict[str, Stage] = {}
        self._attached: list[Channel] = []
        try:
            for name in self.order:
                decl = graph.stages[name]
                readers, writers = attach_readers(self.run_id, graph, name), attach_writers(self.run_id, graph, name)
                self._attached += [*readers.values(), *writers.values()]
                stage = set_up(impls[name], make_context(graph, name, impls[name], self.run_id, run_dir))
                self.stages[name] = stage
                self.runners[name] = StageRunner(name, decl, stage, readers, writers, SpanRecorder(None, 0))
        except BaseException:
            self.close()
            raise

    def step_all(self, rounds: int = 1) -> None:
        """Call each stage once per round, writers before their readers."""
        for _ in range(rounds):
            for name in self.order:
                self.runners[name].step_once()

    def run_threads(self, duration: float) -> None:
        """Run every stage's own loop (timer or trigger) in a thread for `duration` seconds."""
        stop = threading.Event()
        errors: list[BaseException] = []

        def body(runner: StageRunner) -> None:
            try:
                runner.run(lambda: "stop" if stop.is_set() else None)
            except BaseException as exc:  # surfaced to the caller below
                errors.append(exc)
                stop.set()

        threads = [threading.Thread(target=body, args=(r,), daemon=True) for r in self.runners.values()]
        for t in threads:
            t.start()
        stop.wait(duration)
        stop.set()
        for t in threads:
            t.join(5)
        if errors:
            raise errors[0]

    def profile(self) -> dict[str, dict]:
        out = {}
        for name, r in self.runners.items():
            spans: np.ndarray = r.recorder.spans()
            out[name] = stage_profile(spans, self.graph.stages[name].rate_hz, {"drops": r.reader_drops()}, 0)
        return out

    def close(self) -> None:
        for stage in self.stages.values():
            stage.teardown()
        self.stages = {}
        for ch in self._attached:
            ch.close()
        self._attached = []
        close_and_unlink(self.channels.values())
        self.channels = {}

    def __enter__(self) -> LocalPipeline:
        return self

    def __exit__(self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
