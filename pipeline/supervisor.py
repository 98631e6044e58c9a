"""The supervisor: one OS process per stage, watched, restarted by policy, swapped, cleaned up.

It creates every channel (so it owns every segment and unlinks them on every exit path it
survives), spawns each stage with `python -m pipeline.stage_process` in its own process group,
then loops at 20 Hz: answer the control socket, reap exits and restart by policy with backoff,
kill stages whose heartbeat stopped, drain trace rings, drive hot swaps. If the supervisor itself
is killed with SIGKILL, its stages exit on their own (parent-death signal) and the next start
sweeps the segments it left.
"""

from __future__ import annotations

import contextlib
import os
import resource
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pipeline.channels import Channel, close_and_unlink, create_graph_channels
from pipeline.checks import resolve_graph
from pipeline.control import ControlServer
from pipeline.graph import IMPL, Graph, StageDecl
from pipeline.internal import (
    CONTROL_SPEC,
    SPAN_FIELDS,
    STATUS_SPEC,
    TRACE_DEPTH,
    TRACE_SPEC,
    control_channel,
    status_channel,
    trace_channel,
)
from pipeline.profile import achieved_hz, chrome_trace, stage_profile
from pipeline.progress import ProgressLine
from pipeline.results import merge_records, merge_results
from pipeline.runfolder import run_id_for, write_json
from pipeline.stage_process import launch
from shm import Ring, Slot, sweep_stale

LOOP_S = 0.05
SWAP_TIMEOUT_S = 180.0
STOP_GRACE_S = 1.5  # then SIGKILL: shutdown completes within 2 s
MAX_BACKOFF_S = 30.0


@dataclass
class Instance:
    """One process of a stage (a stage has several over its life: restarts, swaps)."""

    stage: str
    gen: int
    impl: str
    proc: subprocess.Popen[bytes]
    status: Slot
    control: Slot
    trace_owner: Ring
    trace: Ring
    started: float
    log_path: Path

    def last_status(self) -> dict[str, Any]:
        msg = self.status.read()
        return msg.meta if msg is not None else {"state": "starting"}

    def command(self, cmd: str) -> None:
        self.control.write({}, {"cmd": cmd})

    def channels(self) -> list[Channel]:
        return [self.status, self.control, self.trace, self.trace_owner]


@dataclass
class StageState:
    name: str
    decl: StageDecl
    impl: str
    current: Instance | None = None
    standby: Instance | None = None
    restarts: int = 0
    next_start: float | None = None
    ended: str | None = None  # why the stage is not running any more
    revert: bool = False  # respawn the current impl when the yielding process exits
    spans: list[np.ndarray] = field(default_factory=list)
    final_status: dict[str, Any] = field(default_factory=dict)
    swap: dict[str, Any] | None = None
    swaps: list[dict[str, Any]] = field(default_factory=list)
    gens: int = 0


class Supervisor:
    def __init__(self, graph: Graph, graph_file: str, run_dir: Path, progress: ProgressLine | None = None):
        # the channels' layouts as created (and handed to every stage process), taken from the ports
        # where the file leaves them out
        self.graph = graph if graph.resolved else resolve_graph(graph, graph_file)[0]
        self.graph_file = graph_file
        self.run_dir = run_dir
        self.run_id = run_id_for(run_dir)
        self.user_error: str | None = None
        self.stages = {n: StageState(n, d, d.impl) for n, d in graph.stages.items()}
        self.channels: dict[str, Channel] = {}
        self.server: ControlServer | None = None
        self.stop_reason: str | None = None
        self.gave_up: str | None = None  # the stage whose failure stopped the run (restart.on_give_up)
        self.t0_ns = 0
        self.cpu0 = 0.0
        self.wall0 = 0.0
        self.startup_s: float | None = None  # until every stage finished setup (the start barrier)
        self.progress = progress  # the terminal's progress line, once the stages run

    # ---- lifecycle -----------------------------------------------------------------------------
    def run(self, duration: float | None) -> dict[str, Any]:
        """Run until `duration` s pass, a `stop` arrives, a signal, or every stage has ended."""
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            self._start()
            end = time.monotonic() + duration if duration is not None else None
            while self.stop_reason is None:
                self._iterate()
                if end is not None and time.monotonic() >= end:
                    self.stop_reason = "duration"
                elif all(s.ended for s in self.stages.values()):
                    self.stop_reason = "all stages ended"
            wall_s, cpu_s = self._shutdown()
            self._cleanup()  # segments gone before the (slower) writing of results
            return self._write_results(wall_s, cpu_s)
        except BaseException:
            self._kill_all()
            raise
        finally:
            self._cleanup()
            for s, h in old.items():
                signal.signal(s, h)

    def _on_signal(self, signum: int, frame: object) -> None:
        self.stop_reason = signal.Signals(signum).name

    def _start(self) -> None:
        sweep_stale()
        (self.run_dir / "graph.yaml").write_text(yaml.safe_dump(self.graph.model_dump(mode="json"),
                                                                sort_keys=False))
        self.channels = create_graph_channels(self.run_id, self.graph)
        self.server = ControlServer(self.run_dir / "control.sock")
        write_json(self.run_dir / "run.json", {"run": self.run_id, "supervisor_pid": os.getpid(),
                                               "graph": self.graph_file, "clock": self.graph.clock,
                                               "started": time.time()})
        self.t0_ns = time.monotonic_ns()
        for st in self.stages.values():  # each waits after setup until all are set up
            st.current = self._spawn(st, st.impl, "start")
        self.wall0 = time.monotonic()
        self.cpu0 = self._cpu_s()

    @staticmethod
    def _cpu_s() -> float:
        ru = resource.getrusage(resource.RUSAGE_SELF)
        return ru.ru_utime + ru.ru_stime

    def _spawn(self, st: StageState, impl: str, role: str, predecessor: Instance | None = None) -> Instance:
        gen = st.gens
        st.gens += 1
        made: list[Channel] = []
        try:
            status = Slot.create(self.run_id, status_channel(st.name, gen), STATUS_SPEC)
            made.append(status)
            control = Slot.create(self.run_id, control_channel(st.name, gen), CONTROL_SPEC)
            made.append(control)
            trace_owner = Ring.create(self.run_id, trace_channel(st.name, gen), TRACE_SPEC, depth=TRACE_DEPTH)
            made.append(trace_owner)
            trace = Ring.attach(self.run_id, trace_channel(st.name, gen), TRACE_SPEC)
            made.append(trace)
            spec = {"run": self.run_id, "stage": st.name, "gen": gen, "impl": impl, "role": role,
                    "graph": self.graph.model_dump(mode="json"), "supervisor_pid": os.getpid(),
                    "threads": st.decl.thread_count, "cpu": st.decl.cpu,
                    "predecessor_gen": predecessor.gen if predecessor is not None else None,
                    "run_dir": str(self.run_dir.resolve()), "graph_file": self.graph_file}
            spec_path = self.run_dir / "stages" / f"{st.name}.{gen}.json"
            write_json(spec_path, spec)
            log_path = self.run_dir / "logs" / f"{st.name}.{gen}.log"
            proc = launch(spec_path, log_path)
        except BaseException:
            close_and_unlink(made)
            raise
        return Instance(st.name, gen, impl, proc, status, control, trace_owner, trace, time.monotonic(),
                        log_path)

    @staticmethod
    def _kill(inst: Instance) -> None:
        """SIGKILL the stage's whole process group (its own workers included)."""
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(inst.proc.pid, signal.SIGKILL)

    # ---- the loop ------------------------------------------------------------------------------
    def _iterate(self) -> None:
        assert self.server is not None
        for conn, req in self.server.poll(LOOP_S):
            try:
                self._handle(conn, req)
            except Exception as exc:  # a bad request must never take the pipeline down
                ControlServer.reply(conn, {"ok": False, "error": f"{type(exc).__name__}: {exc}"})
        now = time.monotonic()
        for st in self.stages.values():
            for inst in (st.current, st.standby):
                if inst is not None:
                    self._drain(st, inst)
            self._watch(st, now)
            self._advance_swap(st, now)
        if self.startup_s is None:
            self._release_start(now)
        elif self.progress is not None:
            self.progress.poll(now)

    def _release_start(self, now: float) -> None:
        """The start barrier: no stage runs until every stage has finished setup (or ended), so a
        stage with a slow setup (a model load) does not miss the start of the first episode."""
        for st in self.stages.values():
            if st.ended is not None:
                continue
            if st.current is None or st.current.last_status().get("state") not in ("ready", "running"):
                return
        for st in self.stages.values():
            if st.current is not None:
                st.current.command("run")
        self.startup_s = now - self.wall0

    def _drain(self, st: StageState, inst: Instance) -> None:
        while (m := inst.trace.read()) is not None:
            st.spans.append(m.arrays["spans"][: m.meta["n"]].copy())

    def _retire(self, st: StageState, inst: Instance) -> dict[str, Any]:
        """An instance's process has exited: keep its last status and spans, drop its channels."""
        self._drain(st, inst)
        status = inst.last_status()
        status["exit_code"] = inst.proc.returncode
        status["trace_drops"] = inst.trace.drops
        st.final_status = status
        close_and_unlink(inst.channels())
        return status

    def _watch(self, st: StageState, now: float) -> None:
        inst = st.current
        if inst is None:
            if st.next_start is not None and now >= st.next_start and st.swap is None:
                st.next_start = None
                try:  # restarted before the start barrier opened: it waits at the barrier too
                    st.current = self._spawn(st, st.impl, "run" if self.startup_s is not None else "start")
                except OSError as exc:
                    st.ended = f"failed (cannot start: {exc})"
            return
        code = inst.proc.poll()
        if code is None:
            self._check_heartbeat(inst, st.decl)
            return
        status = self._retire(st, inst)
        st.current = None
        if status.get("user_error"):  # the stage refused its input: no restart can fix that
            st.ended = f"failed ({status.get('error')})"
            self.user_error = self.user_error or status.get("error")
            self.stop_reason = f"stage {st.name}: {status.get('error')}"
            return
        if status.get("state") == "finished":
            st.ended = f"finished ({status.get('error')})"
            self.stop_reason = f"stage {st.name} finished: {status.get('error')}"
            return
        if st.swap is not None:
            return  # yielded (or died) during a swap: the swap decides what runs next
        if st.revert:  # a swap failed after the old process had yielded: bring the old impl back
            st.revert = False
            st.next_start = now
            return
        failed = code != 0
        policy = st.decl.restart
        wants = policy.policy == "always" or (policy.policy == "on-failure" and failed)
        if wants and st.restarts < policy.max:
            delay = min(MAX_BACKOFF_S, policy.backoff_s * (2 ** st.restarts))
            st.restarts += 1
            st.next_start = now + delay
        else:
            why = status.get("error") or f"exit code {code}"
            st.ended = f"failed ({why})" if failed else "stopped"
            if failed and policy.on_give_up == "stop":
                self.gave_up = self.gave_up or st.name
                self.stop_reason = f"stage {st.name} failed for good after {st.restarts} restarts: {why}"

    def _check_heartbeat(self, inst: Instance, decl: StageDecl) -> None:
        status = inst.last_status()
        if status.get("state") != "running":
            return
        if (time.monotonic_ns() - status["heartbeat_ns"]) / 1e9 > decl.hang_timeout_s:
            self._kill(inst)  # hung: its exit is handled (and restarted by policy) next loop

    # ---- hot swap --------------------------------------------------------------------------------
    def _start_swap(self, st: StageState, impl: str, conn: Any) -> str | None:
        if st.swap is not None:
            return f"stage {st.name!r} is already being swapped"
        if self.startup_s is None:
            return "the pipeline is still starting (stages in setup): swap once every stage runs"
        if st.current is None:
            return f"stage {st.name!r} is not running"
        if not IMPL.match(impl):
            return f"{impl!r}: expected 'package.module:Class'"
        # The implementation is imported and its params checked in the new process, not here: an
        # import of a model library must not stall the supervisor's loop.
        try:
            st.standby = self._spawn(st, impl, "standby", predecessor=st.current)
        except OSError as exc:
            return f"cannot start the new implementation: {exc}"
        st.swap = {"impl": impl, "conn": conn, "phase": "setup", "requested": time.monotonic()}
        return None

    def _advance_swap(self, st: StageState, now: float) -> None:
        sw = st.swap
        if sw is None or st.standby is None:
            return
        new = st.standby
        code = new.proc.poll()
        if code is not None:  # the replacement died before taking over: keep (or bring back) the old one
            status = self._retire(st, new)
            st.standby = None
            st.swap = None
            if st.current is None:
                st.next_start = now
            elif sw["phase"] == "handover":
                st.revert = True  # the old one was told to yield: restart it once it has gone
            self._answer(sw, {"ok": False, "error": f"new implementation failed: "
                                                    f"{status.get('error') or f'exit code {code}'}"})
            return
        status = new.last_status()
        if sw["phase"] == "setup" and status.get("state") == "ready":
            sw["phase"] = "handover"
            sw["setup_s"] = status.get("setup_s")
            sw["handover_at"] = now
            if st.current is not None:
                st.current.command("yield")
            new.command("run")
        elif sw["phase"] == "handover":
            old = st.current
            if old is not None:
                if old.last_status().get("state") == "yielded" and now - sw["handover_at"] > 2.0:
                    self._kill(old)  # yielded but stuck in teardown
                elif now - sw["requested"] > SWAP_TIMEOUT_S:
                    self._kill(new)  # the old one never yielded: give up on the new one
                return
            if status.get("state") != "running":
                return
            sw.setdefault("running_at", now)
            if not status.get("first_out_ns") and now - sw["running_at"] < 2.0:
                return  # wait a little for the first output, to measure the gap
            old_last = st.final_status.get("last_out_ns") or 0
            first = status.get("first_out_ns") or 0
            gap_ms = (first - old_last) / 1e6 if old_last and first else None
            record = {"impl": sw["impl"], "from_impl": st.impl, "setup_s": sw.get("setup_s"),
                      "gap_ms": round(gap_ms, 3) if gap_ms is not None else None,
                      "at_s": round((time.monotonic_ns() - self.t0_ns) / 1e9, 3)}
            st.swaps.append(record)
            st.impl = sw["impl"]
            st.current, st.standby, st.swap = new, None, None
            st.next_start, st.ended, st.revert = None, None, False
            self._answer(sw, {"ok": True, "stage": st.name, **record})
        if st.swap is not None and now - sw["requested"] > SWAP_TIMEOUT_S:
            self._kill(new)  # its exit is handled above on the next loop

    @staticmethod
    def _answer(sw: dict[str, Any], doc: dict[str, Any]) -> None:
        if sw.get("conn") is not None:
            ControlServer.reply(sw["conn"], doc)
            sw["conn"] = None

    # ---- control requests ------------------------------------------------------------------------
    def _handle(self, conn: Any, req: dict[str, Any]) -> None:
        cmd = req.get("cmd")
        if cmd == "status":
            ControlServer.reply(conn, {"ok": True, **self.status()})
        elif cmd == "stop":
            self.stop_reason = "stop command"
            ControlServer.reply(conn, {"ok": True})
        elif cmd == "swap":
            st = self.stages.get(req.get("stage", ""))
            if st is None:
                ControlServer.reply(conn, {"ok": False, "error": f"no stage {req.get('stage')!r} (stages: "
                                                                 f"{', '.join(self.stages)})"})
                return
            err = self._start_swap(st, str(req.get("impl", "")), conn)
            if err is not None:
                ControlServer.reply(conn, {"ok": False, "error": err})
        else:
            ControlServer.reply(conn, {"ok": False, "error": f"unknown command {cmd!r} "
                                                             "(expected status, swap or stop)"})

    def status(self) -> dict[str, Any]:
        """The `status RUN --json` shape (contract)."""
        out = {}
        now_ns = time.monotonic_ns()
        for st in self.stages.values():
            inst = st.current
            recent = [s for s in st.spans[-20:]]
            spans = np.concatenate(recent) if recent else np.zeros((0, len(SPAN_FIELDS)), np.int64)
            spans = spans[spans[:, 0] > now_ns - 3_000_000_000] if spans.size else spans
            state = inst.last_status().get("state") if inst else (st.ended or "restarting")
            out[st.name] = {"pid": inst.proc.pid if inst else None, "state": state, "impl": st.impl,
                            "restarts": st.restarts, "achieved_hz": achieved_hz(spans),
                            "swaps": st.swaps}
        return {"run": str(self.run_dir), "stages": out}

    # ---- shutdown --------------------------------------------------------------------------------
    def _instances(self) -> list[tuple[StageState, Instance]]:
        return [(st, i) for st in self.stages.values() for i in (st.current, st.standby) if i is not None]

    def _shutdown(self) -> tuple[float, float]:
        """Stop every process (SIGKILL after the grace period), keep their spans; (wall s, CPU s)."""
        cpu_s = self._cpu_s() - self.cpu0
        wall_s = time.monotonic() - self.wall0
        for _st, inst in self._instances():
            with contextlib.suppress(Exception):
                inst.command("stop")
        deadline = time.monotonic() + STOP_GRACE_S
        instances = self._instances()
        for _st, inst in instances:  # every process gone first: retiring one (its spans) takes time
            try:
                inst.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self._kill(inst)
        for st, inst in instances:
            inst.proc.wait()
            self._retire(st, inst)
            st.current = st.standby = None
            if st.swap is not None:
                self._answer(st.swap, {"ok": False, "error": "pipeline stopped during the swap"})
                st.swap = None
        return wall_s, cpu_s

    def _kill_all(self) -> None:
        for _st, inst in self._instances():
            self._kill(inst)
            inst.proc.wait()
            close_and_unlink(inst.channels())

    def _cleanup(self) -> None:
        close_and_unlink(self.channels.values())
        self.channels = {}
        if self.server is not None:
            self.server.close()
            self.server = None

    def _write_results(self, wall_s: float, cpu_s: float) -> dict[str, Any]:
        spans = {n: (np.concatenate(st.spans) if st.spans else np.zeros((0, len(SPAN_FIELDS)), np.int64))
                 for n, st in self.stages.items()}
        profile = {"stages": {n: stage_profile(spans[n], st.decl.rate_hz, st.final_status, st.restarts)
                              for n, st in self.stages.items()}}
        for n, st in self.stages.items():
            profile["stages"][n]["impl"] = st.impl
            profile["stages"][n]["swaps"] = st.swaps
            profile["stages"][n]["ended"] = st.ended
            profile["stages"][n]["trace_drops"] = st.final_status.get("trace_drops", 0)
        for p in profile["stages"].values():
            total = p["steps"] + p["missed_ticks"]
            p["missed_ticks_pct"] = round(100 * p["missed_ticks"] / total, 3) if p["target_hz"] and total else None
        write_json(self.run_dir / "profile.json", profile)
        write_json(self.run_dir / "trace.json", chrome_trace(spans, self.t0_ns))
        merge_records(self.run_dir)
        summary = {**merge_results(self.run_dir), "graph": self.graph_file, "mode": self.graph.clock,
                   "duration_s": round(wall_s, 3),
                   "startup_s": round(self.startup_s, 3) if self.startup_s is not None else None,
                   "stop_reason": self.stop_reason, "user_error": self.user_error, "gave_up": self.gave_up,
                   "supervisor_cpu_pct": round(100 * cpu_s / wall_s, 3) if wall_s > 0 else None,
                   "stages": {n: {"impl": st.impl, "restarts": st.restarts, "ended": st.ended}
                              for n, st in self.stages.items()}}
        write_json(self.run_dir / "summary.json", summary)
        return summary
