"""Hosting one stage inside its process: attach, setup, wait for the go, run, report, tear down.

The stage talks to the supervisor only through shared memory: it writes its status slot (state,
counters, heartbeat) and reads its control slot (`run`, `yield`, `stop`).
"""

from __future__ import annotations

import logging
import os
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipeline.channels import attach_readers, attach_writers, claim_writers, release_writers
from pipeline.checks import resolve_stage
from pipeline.context import make_context, set_up
from pipeline.errors import UserError
from pipeline.graph import Graph
from pipeline.internal import (
    CONTROL_SPEC,
    STATUS_SPEC,
    TRACE_SPEC,
    control_channel,
    status_channel,
    trace_channel,
)
from pipeline.runner import POLL_S, StageRunner
from pipeline.stage import StageContext
from pipeline.tracing import SpanRecorder
from shm import Ring, Slot, TransportError

ERROR_MAX = 1000  # characters of an error kept in the status (its slot holds 4 KiB of metadata)


class Host:
    def __init__(self, spec: dict[str, Any], signalled: Callable[[], bool]):
        self.spec = spec
        self.signalled = signalled
        self.graph = Graph.model_validate(spec["graph"])
        self.name: str = spec["stage"]
        self.gen: int = spec["gen"]
        self.run_id: str = spec["run"]
        self.parent: int = spec["supervisor_pid"]
        self.decl = self.graph.stages[self.name]
        self.status = Slot.attach(self.run_id, status_channel(self.name, self.gen), STATUS_SPEC)
        self.control = Slot.attach(self.run_id, control_channel(self.name, self.gen), CONTROL_SPEC)
        self.trace = Ring.attach(self.run_id, trace_channel(self.name, self.gen), TRACE_SPEC, reader=False)
        self._last_ctl = 0
        self.runner: StageRunner | None = None
        self.setup_s = 0.0
        self.state = "setup"
        self.error = ""
        self.ring_cursors: dict[str, int] = {}
        self.ctx: StageContext | None = None
        self.user_error = False

    def report(self, state: str | None = None, runner: StageRunner | None = None) -> None:
        if state is not None:
            self.state = state
        r = runner or self.runner
        st = r.stats if r is not None else None
        self.status.write({}, {
            "state": self.state, "pid": os.getpid(), "gen": self.gen, "impl": self.spec["impl"],
            "heartbeat_ns": time.monotonic_ns(), "setup_s": self.setup_s, "error": self.error,
            "steps": st.steps if st else 0, "budget_misses": st.budget_misses if st else 0,
            "publish_timeouts": st.publish_timeouts if st else 0, "torn_inputs": st.torn_inputs if st else 0,
            "bad_inputs": st.bad_inputs if st else 0,
            "missed_ticks": r.missed_ticks if r else 0, "drops": r.reader_drops() if r else 0,
            "first_out_ns": st.first_out_ns if st else 0, "last_out_ns": st.last_out_ns if st else 0,
            "ring_cursors": self.ring_cursors, "user_error": self.user_error,
        })

    def command(self) -> str | None:
        """'stop' on a signal or a dead supervisor, 'finish' when the stage asked for the end, else the
        newest command from the control slot."""
        if self.signalled() or os.getppid() != self.parent:
            return "stop"
        if self.ctx is not None and self.ctx.finished:
            return "finish"
        if self.control.latest_seq() != self._last_ctl:
            msg = self.control.read()
            if msg is not None:
                self._last_ctl = msg.seq
                return msg.meta.get("cmd")
        return None

    def wait_for_go(self) -> str:
        """'run' or 'stop'. A stage that asked to finish during setup stops here."""
        while True:
            cmd = self.command()
            if cmd == "finish":
                return "stop"
            if cmd in ("run", "stop"):
                return cmd
            self.control.wait(self._last_ctl, POLL_S)
            self.report()

    def predecessor_cursors(self) -> dict[str, int]:
        """Where the process this one replaces stopped reading its rings (from its last status)."""
        gen = self.spec.get("predecessor_gen")
        if gen is None:
            return {}
        try:
            st = Slot.attach(self.run_id, status_channel(self.name, gen), STATUS_SPEC)
        except TransportError:
            return {}
        try:
            msg = st.read()
            return dict(msg.meta.get("ring_cursors", {})) if msg is not None else {}
        finally:
            st.close()

    def serve(self) -> int:
        self.report("setup")
        # Checked again here: a hot swap brings an implementation the graph check never saw.
        resolved = resolve_stage(self.graph, self.name, self.spec.get("graph_file", "<graph>"), self.spec["impl"])
        writers = attach_writers(self.run_id, self.graph, self.name)
        readers: dict[str, Slot | Ring] = {}
        ctx = make_context(self.graph, self.name, resolved, self.run_id,
                           Path(self.spec["run_dir"]) if self.spec.get("run_dir") else None)
        self.ctx = ctx
        t0 = time.monotonic()
        stage = set_up(resolved, ctx)
        try:
            if "torch" in sys.modules:  # a model loaded in setup: hold its pool to the stage's share
                sys.modules["torch"].set_num_threads(self.decl.thread_count)
            self.setup_s = time.monotonic() - t0
            self.report("ready")
            go = "run" if self.spec["role"] == "run" else self.wait_for_go()
            if go != "run":
                self.report("stopped")
                return 0
            # Writers first: a replacement waits here until its predecessor has let go, and only then
            # takes over its ring cursors, so no message is read twice or skipped.
            claim_writers(writers, self.decl.hang_timeout_s)
            readers = attach_readers(self.run_id, self.graph, self.name, self.predecessor_cursors())
            self.runner = StageRunner(self.name, self.decl, stage, readers, writers,
                                      SpanRecorder(self.trace, self.gen), heartbeat=lambda r: self.report())
            self.report("running")
            cmd = self.runner.run(self.command)
            if cmd == "yield":
                self.ring_cursors = {r.channel: r.cursor for r in readers.values() if isinstance(r, Ring)}
                self.report("yielded")  # cursors out before the writer roles go
                release_writers(writers)
            elif cmd == "finish":
                self.error = ctx.finished or ""
                self.report("finished")
            else:
                self.report("stopped")
            for r in readers.values():  # reader entries back before a possibly slow teardown
                r.close()
            return 0
        finally:
            stage.teardown()
            for ch in (*readers.values(), *writers.values()):
                ch.close()


def host_stage(spec: dict[str, Any], signalled: Callable[[], bool]) -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format=f"%(asctime)s {spec['stage']}[{spec['gen']}] %(levelname)s %(message)s")
    host = Host(spec, signalled)
    try:
        return host.serve()
    except UserError as exc:  # bad input (an episode file, a scene): one line, no traceback, no restart
        print(f"error: {exc}", file=sys.stderr)
        host.error = str(exc)[:ERROR_MAX]
        host.user_error = True
        host.report("failed")
        return 1
    except Exception as exc:
        traceback.print_exc()
        host.error = f"{type(exc).__name__}: {exc}"[:ERROR_MAX]
        host.report("failed")
        return 1
    finally:
        host.status.close()
        host.control.close()
        host.trace.close()
