"""Running a plan: each cell's missing episodes as `python -m pipeline run` runs, N at once, with a
progress line per cell; resuming what an earlier eval into the same folder left.

A rerun keeps every finished episode whose run has the cell's graph hash, seed, episode file and
clock (it says how many), moves the runs of another hash or seed to `superseded/` (and says so),
and runs the rest: a run interrupted (Ctrl-C, a kill) keeps the episodes it finished, the others run
again. Ctrl-C (or SIGTERM, `kill PID`) sends one SIGTERM to every running `pipeline run` (each in
its own session, so the terminal's signal reaches the eval only), waits for them to write what they
measured, and exits 130.
"""

from __future__ import annotations

import functools
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from tqdm import tqdm

from pipeline.evaluation.plan import Cell, EpisodeRef
from pipeline.evaluation.records import SUPERSEDED, read_rows, units
from pipeline.runfolder import write_json

POLL_S = 0.5
STOP_WAIT_S = 120.0  # after Ctrl-C, how long a run may take to stop and write its results
COMPARED = ("graph_hash", "seed", "episodes_file", "clock")

Say = Callable[[str], None]


@dataclass
class Pending:
    """A run to make: consecutive episodes of the cell's list (one `first`/`stride`/`limit` window)."""

    cell: Cell
    episodes: list[EpisodeRef]
    name: str
    proc: subprocess.Popen | None = None
    log: TextIO | None = None
    rc: int | None = None
    started: float | None = None

    @property
    def run_dir(self) -> Path:
        return self.cell.folder / self.name

    @property
    def marker_path(self) -> Path:
        return self.cell.folder / f"{self.name}.json"

    def command(self) -> list[str]:
        c = self.cell
        window = [f"stages.{s}.params.{k}={v}" for s in c.takers
                  for k, v in (("first", self.episodes[0].index), ("stride", c.stride), ("limit", len(self.episodes)))]
        sets = [a for s in (*c.sets, *window) for a in ("--set", s)]
        return [sys.executable, "-m", "pipeline", "run", c.graph, "--out", str(self.run_dir), "--clock", c.clock,
                "--quiet", *sets]

    def write_marker(self, state: str, **extra: Any) -> None:
        write_json(self.marker_path, {**self.cell.marker(), "episodes": [e.episode_id for e in self.episodes],
                                      "first": self.episodes[0].index, "state": state, "command": self.command(),
                                      "started": self.started, "commit": _commit(), **extra})


@functools.cache
def _commit() -> str | None:
    """The code a run ran (eval.json's commit is the latest eval's into the folder, which may only resume)."""
    from pipeline.evaluation.provenance import commit

    return commit()


@dataclass
class CellState:
    """What a cell has: the rows finished before this eval, the runs it still needs."""

    cell: Cell
    kept: dict[tuple[str, str], bool] = field(default_factory=dict)  # episode key -> success
    pending: list[Pending] = field(default_factory=list)
    superseded: int = 0


def _unique_name(folder: Path, base: str, taken: set[str] = frozenset()) -> str:  # type: ignore[assignment]
    name, n = base, 1
    while name in taken or any((folder / f"{name}{s}").exists() for s in ("", ".json", ".log")):
        n += 1
        name = f"{base}-{n}"
    return name


def _supersede(folder: Path, name: str) -> None:
    dest = folder / SUPERSEDED
    dest.mkdir(exist_ok=True)
    target = _unique_name(dest, name)
    for src, suffix in ((folder / name, ""), (folder / f"{name}.json", ".json"), (folder / f"{name}.log", ".log")):
        if src.exists():
            shutil.move(str(src), str(dest / f"{target}{suffix}"))


def chunks(episodes: Sequence[EpisodeRef], stride: int, size: int) -> list[list[EpisodeRef]]:
    """Runs of consecutive episodes (file indices `stride` apart), at most `size` each."""
    out: list[list[EpisodeRef]] = []
    for e in episodes:
        last = out[-1] if out else None
        if last is not None and len(last) < size and e.index - last[-1].index == stride:
            last.append(e)
        else:
            out.append([e])
    return out


def resume(cell: Cell, chunk: int) -> CellState:
    """Sort out the cell's folder: keep, supersede, and plan the runs still missing."""
    cell.folder.mkdir(parents=True, exist_ok=True)
    state = CellState(cell)
    want = cell.marker()
    planned = {e.key for e in cell.episodes}
    for u in units(cell.folder):
        if any(u.marker.get(k) != want[k] for k in COMPARED):
            state.superseded += len(u.rows)
            _supersede(cell.folder, u.name)
            continue
        for row in u.rows:
            key = (str(row.get("scene_id")), str(row["episode_id"]))
            if key in planned:
                state.kept.setdefault(key, bool(row["success"]))
    missing = [e for e in cell.episodes if e.key not in state.kept]
    taken: set[str] = set()
    for group in chunks(missing, cell.stride, chunk):
        name = _unique_name(cell.folder, f"r{group[0].index:04d}", taken)
        taken.add(name)
        state.pending.append(Pending(cell, group, name))
    return state


class CellProgress:
    """The cell's line: agent, mode, episodes done of N, the running SR, the time left (tqdm).
    Not on a terminal: one plain line each time an episode finishes."""

    def __init__(self, state: CellState, out: TextIO, live: bool, position: int = 0):
        self.state, self.out, self.live = state, out, live
        c = state.cell
        self.total, self.desc = len(c.episodes), f"{c.agent} {c.mode}"
        self.last = -1
        self.bar = tqdm(total=self.total, initial=len(state.kept), desc=self.desc, file=out, smoothing=0,
                        bar_format="{desc}: {n_fmt}/{total_fmt} episodes{postfix} [{elapsed} elapsed, "
                                   "{remaining} left]", mininterval=0, position=position) if live else None

    def update(self) -> None:
        done = dict(self.state.kept)
        planned = {e.key for e in self.state.cell.episodes}
        for p in self.state.pending:
            if p.started is not None:
                for r in read_rows(p.run_dir):
                    key = (str(r.get("scene_id")), str(r["episode_id"]))
                    if key in planned:
                        done.setdefault(key, bool(r["success"]))
        n = len(done)
        sr = f"SR {sum(done.values()) / n:.3f}" if n else "SR -"
        if self.bar is not None:
            self.bar.n = n
            self.bar.set_postfix_str(sr, refresh=False)
            self.bar.refresh()
        elif n != self.last:
            print(f"{self.desc}: {n}/{self.total} episodes, {sr}", file=self.out, flush=True)
        self.last = n

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _start(p: Pending) -> None:
    p.started = time.time()
    p.write_marker("running")
    p.log = open(p.cell.folder / f"{p.name}.log", "w")  # noqa: SIM115 (closed in _finish)
    p.proc = subprocess.Popen(p.command(), stdin=subprocess.DEVNULL, stdout=p.log, stderr=subprocess.STDOUT,
                              start_new_session=True)


def _finish(p: Pending, rc: int, stopped: bool = False, **extra: Any) -> str:
    """Record how the run ended: done (every planned episode finished), interrupted (by a signal, or
    stopped before its last episode), or failed."""
    p.rc = rc
    if p.log is not None:
        p.log.close()
    got = {r["episode_id"] for r in read_rows(p.run_dir)}
    missing = [e.episode_id for e in p.episodes if e.episode_id not in got]
    signalled = rc in (130, -signal.SIGINT, -signal.SIGTERM)
    state = "done" if rc == 0 and not missing else "interrupted" if stopped or signalled else "failed"
    p.write_marker(state, rc=rc, missing=missing, ended=time.time(), **extra)
    return state


def _last_line(path: Path) -> str:
    try:
        lines = [s for s in path.read_text(errors="replace").splitlines() if s.strip()]
    except OSError:
        return ""
    errors = [s for s in lines if s.startswith("error:")]
    return (errors or lines or [""])[-1]


def run_cells(states: list[CellState], workers: int, out: TextIO, live: bool) -> list[Pending]:
    """Run the cells' pending runs in order, `workers` at once (a cell's last runs beside the next
    cell's first: no worker waits for a cell's tail), a progress line per cell; returns those that
    failed. Ctrl-C: stops them."""
    progress = [CellProgress(s, out, live, i) for i, s in enumerate(states)]
    queue = [p for s in states for p in s.pending]
    running: list[Pending] = []
    failed: list[Pending] = []
    try:
        while queue or running:
            while queue and len(running) < workers:
                p = queue.pop(0)
                _start(p)
                running.append(p)
            for p in list(running):
                assert p.proc is not None
                rc = p.proc.poll()
                if rc is not None:
                    running.remove(p)
                    if _finish(p, rc) != "done":
                        failed.append(p)
            for bar in progress:
                bar.update()
            if queue or running:
                time.sleep(POLL_S)
    except KeyboardInterrupt:
        _stop(running)
        for bar in progress:
            bar.update()
        raise
    finally:
        for bar in progress:
            bar.close()
    return failed


def _stop(running: list[Pending]) -> None:
    """One SIGTERM to each running run (a run started from a background job has SIGINT ignored; both
    `pipeline run` clocks stop on SIGTERM as on Ctrl-C), then wait for it to write what it measured
    (a second Ctrl-C or SIGTERM is ignored meanwhile: it would leave runs behind); after STOP_WAIT_S
    its process group is killed."""
    live = [p for p in running if p.proc is not None and p.proc.poll() is None]
    if live:
        print(f"stopping {len(live)} runs (each writes what it measured)...", file=sys.stderr, flush=True)
    old = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for p in live:
            assert p.proc is not None
            os.kill(p.proc.pid, signal.SIGTERM)
        deadline = time.monotonic() + STOP_WAIT_S
        for p in running:
            assert p.proc is not None
            try:
                rc = p.proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.proc.pid, signal.SIGKILL)
                rc = p.proc.wait()
            _finish(p, rc, stopped=True)
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def run_plan(cells: list[Cell], workers: int, chunk: int, say: Say, out: TextIO = sys.stderr,
             live: bool | None = None) -> list[Pending]:
    """Resume and run every cell in order; returns the runs that failed. Consecutive sync and lockstep
    cells share the workers; a wall-clock real cell runs alone, one run at a time (they share the CPUs)."""
    live = out.isatty() if live is None else live
    failed: list[Pending] = []
    batch: list[CellState] = []
    for cell in cells:
        state = resume_and_say(cell, chunk, say)
        if not state.pending:
            continue
        if cell.clock != "real":
            batch.append(state)
            continue
        failed += run_cells(batch, workers, out, live) if batch else []
        batch = []
        failed += run_cells([state], 1, out, live)
    failed += run_cells(batch, workers, out, live) if batch else []
    say_failed(failed, say)
    return failed


def resume_and_say(cell: Cell, chunk: int, say: Say) -> CellState:
    """resume(), saying what it kept and what it moved aside."""
    state = resume(cell, chunk)
    name = f"{cell.agent} {cell.mode}"
    if state.superseded:
        say(f"{name}: {state.superseded} episodes finished with another graph or seed (not hash "
            f"{cell.graph_hash}, seed {cell.seed}): moved to {cell.folder / SUPERSEDED}, run again")
    if state.kept:
        say(f"{name}: {len(state.kept)} of {len(cell.episodes)} episodes already finished (graph hash "
            f"{cell.graph_hash}, seed {cell.seed}): skipped")
    return state


def say_failed(failed: list[Pending], say: Say) -> None:
    for p in failed:
        say(f"{p.cell.agent} {p.cell.mode}: run {p.run_dir} failed (exit {p.rc}): "
            f"{_last_line(p.cell.folder / f'{p.name}.log')}")
