"""Lockstep across processes: one OS process per stage, driven by the schedule (the coordinator).

Each stage runs in `python -m pipeline.stage_process SPEC` (role `lockstep`, `pipeline.lockstep_host`)
and answers the coordinator over a socket pair, one pickled message each way:

    segment RUN_ID   attach to an episode's channels (a fresh stage instance; the source kept)  -> ok
    episode I        the episode source starts episode I                                          -> key
    start T S M      read the inputs at virtual time T (S steps so far, M missed ticks)          -> ok
                     ... then run the step                                                        -> StepResult
    commit T         publish the held outputs stamped T                                           -> out seq
    end              drop the episode's channels (a fresh stage torn down)          -> (drops, results)
    close            tear down, the digest of everything published                -> (sha256, messages)

`start` answers twice: once the inputs are read (so the coordinator may commit what comes later),
and once the step has run. The coordinator waits for the second only when it needs it: at the
step's commit, or at once when its latency is its wall time (`measured`). Every channel is created
and unlinked by the coordinator. A stage whose process dies, or does not answer within its hang
timeout (a step) or 10 minutes (a setup), ends the run as a failed step does (`StageFailed`).
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import time
from multiprocessing.connection import Connection
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pipeline.channels import Channel, close_and_unlink, create_graph_channels
from pipeline.checks import topological_order
from pipeline.errors import UserError
from pipeline.lockstep import EpisodeSource, Lane, StageFailed, StepResult, VirtualClock, make_lane
from pipeline.runfolder import write_json
from pipeline.stage_process import launch

if TYPE_CHECKING:
    from pipeline.lockstep_run import LockstepRun

SETUP_TIMEOUT_S = 600.0  # a model load, an episode's scene
CLOSE_GRACE_S = 5.0


class StageProcess:
    """The coordinator's end of one stage's process."""

    def __init__(self, name: str, proc: subprocess.Popen[bytes], conn: Connection, log_path: Path, hang_s: float):
        self.name = name
        self.proc = proc
        self.conn = conn
        self.log_path = log_path
        self.hang_s = hang_s
        self.unread = 0  # answers owed to messages sent (a `start` owes two)

    def send(self, *msg: Any) -> None:
        try:
            self.conn.send(msg)
        except OSError:
            raise self._died() from None
        self.unread += 2 if msg[0] == "start" else 1

    def recv(self, timeout: float) -> Any:
        try:
            ready = self.conn.poll(timeout)
            reply = self.conn.recv() if ready else None
        except (EOFError, OSError):
            raise self._died() from None
        self.unread -= 1
        if reply is None:
            self.kill()
            raise StageFailed(self.name, f"no answer within {timeout:g} s (killed; its log: {self.log_path})")
        if reply[0] == "user_error":
            raise UserError(reply[1])
        if reply[0] == "error":
            raise StageFailed(self.name, reply[1])
        return reply[1]

    def call(self, *msg: Any, timeout: float | None = None) -> Any:
        self.send(*msg)
        return self.recv(self.hang_s if timeout is None else timeout)

    def _died(self) -> StageFailed:
        code = self.proc.wait()
        return StageFailed(self.name, f"its process exited (code {code}); its log: {self.log_path}")

    def drain(self) -> None:
        """Read (and drop) what is still owed: a step the run no longer needs, an answer left behind
        by an error elsewhere."""
        while self.unread > 0 and self.proc.poll() is None:
            with contextlib.suppress(StageFailed, UserError):
                self.recv(self.hang_s)

    def kill(self) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)


class RemoteExec:
    """A lane's steps in the stage's process."""

    def __init__(self, sp: StageProcess):
        self.sp = sp

    def begin(self, t: int, steps: int, missed: int) -> None:
        try:
            self.sp.call("start", t, steps, missed)
        except (StageFailed, UserError):
            self.sp.unread -= 1  # a step whose inputs could not be read does not run
            raise

    def result(self) -> StepResult:
        return self.sp.recv(self.sp.hang_s)

    def commit(self, commit_ns: int) -> int:
        return self.sp.call("commit", commit_ns)


class StageProcesses:
    """The run's stages, one process each, for the schedule in this process to drive."""

    def __init__(self, run: LockstepRun):
        self.run = run
        self.order = topological_order(run.graph)
        self.procs: dict[str, StageProcess] = {}
        self.src_name = next((n for n in self.order if issubclass(run.impls[n].cls, EpisodeSource)), None)
        self.channels: dict[str, Channel] = {}
        self.segment_open = False

    @property
    def has_source(self) -> bool:
        return self.src_name is not None

    def open(self) -> int:
        """Start every stage's process (their imports and the source's setup run in parallel)."""
        for name in self.order:
            self.procs[name] = self._spawn(name)
        counts = self._gather()
        return counts[self.src_name] if self.src_name is not None else 1

    def _gather(self) -> dict[str, Any]:
        """Every process's answer (each read, so none is left behind for the next call), then the first
        error raised."""
        out, error = {}, None
        for n, sp in self.procs.items():
            try:
                out[n] = sp.recv(SETUP_TIMEOUT_S)
            except (StageFailed, UserError) as exc:
                error = error or exc
        if error is not None:
            raise error
        return out

    def _spawn(self, name: str) -> StageProcess:
        run = self.run
        decl = run.graph.stages[name]
        ours, theirs = socket.socketpair()
        spec = {"run": run.run_id, "stage": name, "gen": 0, "impl": decl.impl, "role": "lockstep",
                "graph": run.graph.model_dump(mode="json"), "supervisor_pid": os.getpid(),
                "threads": decl.thread_count, "cpu": decl.cpu, "run_dir": str(run.run_dir.resolve()),
                "graph_file": run.graph_file, "fd": theirs.fileno(),
                "latency": run.models[name].spec.model_dump(mode="json")}
        spec_path = run.run_dir / "stages" / f"{name}.lockstep.json"
        spec_path.parent.mkdir(parents=True, exist_ok=True)
        write_json(spec_path, spec)
        log_path = run.run_dir / "logs" / f"{name}.lockstep.log"
        log_path.parent.mkdir(parents=True, exist_ok=True)
        try:
            proc = launch(spec_path, log_path, pass_fds=(theirs.fileno(),))
        finally:
            theirs.close()
        conn = Connection(ours.detach())
        return StageProcess(name, proc, conn, log_path, max(60.0, decl.hang_timeout_s))

    def segment(self, i: int) -> tuple[list[Lane], VirtualClock, int | str]:
        run = self.run
        seg_id = f"{run.run_id}-e{i}"
        self.channels = create_graph_channels(seg_id, run.graph)
        self.segment_open = True
        for sp in self.procs.values():  # fresh instances set up in parallel
            sp.send("segment", seg_id)
        self._gather()
        key = self.procs[self.src_name].call("episode", i, timeout=SETUP_TIMEOUT_S) if self.src_name else 0
        lanes = [make_lane(run.graph, n, run.impls[n].cls, run.models[n], RemoteExec(self.procs[n]))
                 for n in self.order]
        return lanes, VirtualClock(), key

    def end_segment(self) -> tuple[dict[str, dict[str, Any] | None], dict[str, int]]:
        """Each fresh stage's results and each stage's reader drops; the episode's channels unlinked."""
        docs: dict[str, dict[str, Any] | None] = {}
        drops: dict[str, int] = {}
        if not self.segment_open:
            return docs, drops
        self.segment_open = False
        try:
            for n, sp in self.procs.items():
                sp.drain()
                if sp.proc.poll() is not None:
                    continue
                with contextlib.suppress(StageFailed):
                    drops[n], docs[n] = sp.call("end", timeout=SETUP_TIMEOUT_S)
        finally:
            close_and_unlink(self.channels.values())
            self.channels = {}
        return docs, drops

    def close(self) -> None:
        """Every process told to close (its digest into the run's records), waited for, killed if stuck."""
        self.end_segment()
        for n, sp in self.procs.items():
            sp.drain()
            if sp.proc.poll() is None:
                with contextlib.suppress(StageFailed, UserError):
                    digest, messages = sp.call("close", timeout=SETUP_TIMEOUT_S)
                    rec = self.run.records[n]
                    rec.digest, rec.messages = digest, messages
        deadline = time.monotonic() + CLOSE_GRACE_S
        for sp in self.procs.values():
            try:
                sp.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                sp.kill()
                sp.proc.wait()
            sp.conn.close()
        self.procs = {}
