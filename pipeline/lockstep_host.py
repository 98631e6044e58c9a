"""One stage's process under the lockstep coordinator (`pipeline.lockstep_procs`): the other end of
its socket pair. It answers each message in order; an error in the stage is an answer too (the
coordinator ends the run), and the process goes on answering until `close`, so every stage's last
results and digest are still written."""

from __future__ import annotations

import logging
import sys
import traceback
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from pipeline.channels import Channel
from pipeline.checks import resolve_stage
from pipeline.context import make_context, set_up
from pipeline.errors import UserError
from pipeline.graph import Graph
from pipeline.latency import LatencyModel, LatencySpec
from pipeline.lockstep import ORIGIN_NS, EpisodeSource, StageRecord, StageWorker, VirtualClock, attach_stage
from pipeline.stage import Stage

log = logging.getLogger("rtnav.lockstep")


class LockstepHost:
    def __init__(self, spec: dict[str, Any], conn: Connection):
        self.conn = conn
        self.graph = Graph.model_validate(spec["graph"])
        self.name: str = spec["stage"]
        self.run_id: str = spec["run"]
        self.run_dir = Path(spec["run_dir"])
        self.resolved = resolve_stage(self.graph, self.name, spec["graph_file"], spec["impl"])
        self.model = LatencyModel(LatencySpec.model_validate(spec["latency"]), self.name, self.graph.seed)
        self.clock = VirtualClock()
        self.record = StageRecord()
        self.source: Stage | None = None
        self.worker: StageWorker | None = None
        self.attached: list[Channel] = []

    def _reply(self, value: Any) -> None:
        self.conn.send(("ok", value))

    def _fail(self, exc: BaseException) -> None:
        if isinstance(exc, UserError):
            self.conn.send(("user_error", str(exc)))
        else:
            traceback.print_exc()
            self.conn.send(("error", f"{type(exc).__name__}: {exc}"))

    def open(self) -> int | None:
        """The episode source is set up once, for the whole run; the number of its episodes."""
        if not issubclass(self.resolved.cls, EpisodeSource):
            return None
        ctx = make_context(self.graph, self.name, self.resolved, self.run_id, self.run_dir)
        ctx.clock_ns, ctx.latency = self.clock, self.model
        self.source = set_up(self.resolved, ctx)
        return self.source.episode_count()  # type: ignore[attr-defined]

    def segment(self, seg_id: str) -> None:
        self.clock.now = ORIGIN_NS
        self.worker = attach_stage(self.graph, self.name, self.resolved, seg_id, self.run_dir, self.source,
                                   self.clock, self.model, self.record, self.attached)
        if "torch" in sys.modules:  # a model loaded in setup: hold its pool to the stage's share
            sys.modules["torch"].set_num_threads(self.graph.stages[self.name].thread_count)

    def end(self) -> tuple[int, dict[str, Any] | None]:
        w, self.worker = self.worker, None
        drops, doc = 0, None
        try:
            if w is not None:
                drops = w.runner.reader_drops()
                if self.source is None:
                    w.stage.teardown()  # writes its last results
                    doc = w.stage.ctx.results
        finally:
            for ch in self.attached:
                ch.close()
            self.attached = []
        return drops, doc

    def close(self) -> tuple[str, int]:
        if self.source is not None:
            self.source.teardown()
            self.source = None
        return self.record.digest, self.record.messages

    def serve(self) -> int:
        try:
            self._reply(self.open())
        except Exception as exc:
            self._fail(exc)
        while True:
            try:
                msg = self.conn.recv()
            except EOFError:  # the coordinator is gone
                return 1
            cmd, args = msg[0], msg[1:]
            try:
                if cmd == "start":
                    assert self.worker is not None
                    self.worker.read(*args)
                    self._reply(None)
                    self._reply(self.worker.step())
                elif cmd == "commit":
                    assert self.worker is not None
                    self.clock.now = args[0]
                    self._reply(self.worker.commit(*args))
                elif cmd == "segment":
                    self._reply(self.segment(*args))
                elif cmd == "episode":
                    self._reply(self.source.start_episode(*args))  # type: ignore[union-attr]
                elif cmd == "end":
                    self._reply(self.end())
                elif cmd == "close":
                    self._reply(self.close())
                    return 0
                else:
                    raise RuntimeError(f"unknown lockstep message {cmd!r}")
            except Exception as exc:
                self._fail(exc)


def host_lockstep(spec: dict[str, Any]) -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format=f"%(asctime)s {spec['stage']}[lockstep] %(levelname)s %(message)s")
    conn = Connection(spec["fd"])
    try:
        host = LockstepHost(spec, conn)
    except Exception as exc:
        if isinstance(exc, UserError):
            conn.send(("user_error", str(exc)))
        else:
            traceback.print_exc()
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return 1
    return host.serve()
