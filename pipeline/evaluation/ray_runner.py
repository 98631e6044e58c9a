"""`eval --ray ADDRESS`: the plan's runs as Ray tasks over a cluster's workers, gathered into the
same eval folder, with the same layout and records, as the local runner's.

Each task runs one planned run (`pipeline run` of one or `--chunk` episodes), exactly the command
the local runner would, on a worker node: in the driver's working directory (every node has the
project checkout and its data at the same path), into a scratch folder of its own; it returns the
run folder as a tar.gz and what `pipeline run` printed, and the driver unpacks it into
`DIR/NAME/MODE/rNNNN/` and writes the marker and log beside it as the local runner does. A worker
lost mid-run: Ray runs its task again elsewhere (`max_retries`), from a fresh scratch folder, so an
episode is neither lost nor kept twice; the `pipeline run` of a lost worker dies with it
(PR_SET_PDEATHSIG). Lockstep and sync runs ask for one CPU each, so several share a node; real runs
on the wall clock also ask for one unit of the custom resource `rtnav_realtime`, which each node
declares once (`ray start ... --resources '{"rtnav_realtime": 1}'`): one per node at a time.

Ctrl-C cancels the tasks in flight (their episodes run again on a rerun); what was gathered is kept.
"""

from __future__ import annotations

import io
import os
import shutil
import socket
import sys
import tarfile
import time
from typing import Any, TextIO

from pipeline.errors import UserError
from pipeline.evaluation.execute import CellProgress, Pending, Say, _finish, resume_and_say, say_failed
from pipeline.evaluation.plan import Cell
from pipeline.evaluation.ray_task import run_remote
from pipeline.interrupt import sigterm_as_interrupt

REALTIME = "rtnav_realtime"  # the custom resource of a wall-clock real run: one per node
RETRIES = 3  # times Ray runs a task again whose worker or node was lost
POLL_S = 1.0
CONNECT_S = 10.0


def check_address(address: str) -> None:
    """One line now if nothing answers at HOST:PORT (Ray's own connect retries for minutes)."""
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise UserError(f"--ray {address}: expected HOST:PORT of the cluster's head, e.g. 10.0.0.5:6379")
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_S).close()
    except OSError as exc:
        raise UserError(f"--ray {address}: no Ray head answers there ({exc.strerror or exc})") from None


def connect(address: str) -> Any:
    """ray, connected to the cluster at `address` (never starting one here); usage stats off."""
    check_address(address)
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    try:
        import ray
    except ImportError:
        raise UserError("--ray: Ray is not installed (pip install '.[ray]')") from None
    import logging

    try:
        ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING, configure_logging=False)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise UserError(f"--ray {address}: cannot connect: {str(exc).splitlines()[0] if str(exc) else exc}") from None
    return ray


def _options(cell: Cell) -> dict[str, Any]:
    res = {REALTIME: 1} if cell.clock == "real" else {}
    return {"num_cpus": 1, "resources": res, "max_retries": RETRIES, "retry_exceptions": False}


def _gather(p: Pending, result: dict[str, Any]) -> None:
    """Unpack the run folder where the local runner would have written it; the log beside it."""
    p.cell.folder.mkdir(parents=True, exist_ok=True)
    if p.run_dir.exists():
        shutil.rmtree(p.run_dir)  # a half-gathered earlier try of this very run
    with tarfile.open(fileobj=io.BytesIO(result["tar"]), mode="r:gz") as tar:
        tar.extractall(p.cell.folder, filter="data")
    (p.cell.folder / f"{p.name}.log").write_text(result["log"].replace("{RUN_DIR}", str(p.run_dir)))


def run_plan_ray(cells: list[Cell], chunk: int, say: Say, address: str, out: TextIO = sys.stderr,
                 live: bool | None = None) -> list[Pending]:
    """Resume every cell, run what is missing as Ray tasks (all cells at once); returns the runs that failed."""
    ray = connect(address)
    try:
        if any(c.clock == "real" for c in cells) and not ray.cluster_resources().get(REALTIME):
            raise UserError(f"--ray {address}: no node declares the resource {REALTIME} that a wall-clock real run "
                            f"needs (start each node with --resources '{{\"{REALTIME}\": 1}}')")
        ray.cloudpickle.register_pickle_by_value(sys.modules[run_remote.__module__])  # no project import there
        task = ray.remote(run_remote)
        live = out.isatty() if live is None else live
        states = [resume_and_say(c, chunk, say) for c in cells]
        progress = [CellProgress(s, out, live) for s in states if s.pending]
        refs: dict[Any, Pending] = {}
        cwd = os.getcwd()
        for s in states:
            for p in s.pending:
                p.started = time.time()
                p.write_marker("running")
                refs[task.options(**_options(s.cell)).remote(p.command(), p.name, cwd)] = p
        failed: list[Pending] = []
        try:
            with sigterm_as_interrupt():  # again: ray.init put its own SIGTERM handler in
                while refs:
                    ready, _ = ray.wait(list(refs), num_returns=1, timeout=POLL_S)
                    for ref in ready:
                        p = refs.pop(ref)
                        try:
                            result = ray.get(ref)
                        except Exception as exc:  # the task failed for good (retries spent): the run did not finish
                            (p.cell.folder / f"{p.name}.log").write_text(f"error: Ray task failed: {exc}\n")
                            result = None
                        if result is not None:
                            _gather(p, result)
                        node = {"ray_node": result["node"]} if result else {}
                        if _finish(p, result["rc"] if result else -1, **node) != "done":
                            failed.append(p)
                    for pr in progress:
                        pr.update()
        except KeyboardInterrupt:
            for ref, p in refs.items():
                ray.cancel(ref, force=True)
                _finish(p, 130, stopped=True)
            raise
        finally:
            for pr in progress:
                pr.close()
        say_failed(failed, say)
        return failed
    finally:
        ray.shutdown()
