"""Pipeline benchmark: a 6-stage chain at 30 Hz carrying 1.2 MB frames, RTNav runtime vs mp.Queue.

    python -m bench.pipeline [--json] [--seconds S]

Chain: a 30 Hz frame source, four pass-through stages, a latency probe; each stage its own OS
process. End-to-end latency is from the source's stamp to the moment the last stage has the frame.
The same chain is then wired through `multiprocessing.Queue` (six processes, queues of 2).
Mid-run, one pass-through of the RTNav chain is hot-swapped to an implementation whose setup takes
1 s (a stand-in for loading a model): the output gap shows whether the load stayed hidden.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from bench.stats import machine, percentiles, table
from pipeline.control import request
from pipeline.timer import Ticker
from shm import Ring

CTX = mp.get_context("spawn")
SHAPE = (480, 640, 4)  # 1.2 MB
RATE_HZ = 30.0
RELAYS = 4
WARMUP_S = 2.0


def chain_graph(inputs: str = "borrow") -> dict[str, Any]:
    frame = {"rgb": {"dtype": "uint8", "shape": list(SHAPE)}}
    chans: dict[str, Any] = {f"c{i}": {"kind": "slot", "cells": 3, "meta_max": 256, "arrays": frame}
                             for i in range(RELAYS + 1)}
    chans["latency"] = {"kind": "ring", "depth": 256, "meta_max": 64,
                        "arrays": {"e2e_us": {"dtype": "float64", "shape": [1]}}}
    stages: dict[str, Any] = {"source": {"impl": "stages.toy:FrameSource", "rate_hz": RATE_HZ, "budget_ms": 10,
                                         "writes": {"frames": "c0"}}}
    for i in range(RELAYS):
        stages[f"relay{i + 1}"] = {"impl": "stages.toy:PassThrough", "trigger": "in", "budget_ms": 10,
                                   "reads": {"in": f"c{i}"}, "writes": {"out": f"c{i + 1}"}, "inputs": inputs}
    stages["probe"] = {"impl": "stages.toy:LatencyProbe", "trigger": "in", "budget_ms": 5,
                       "reads": {"in": f"c{RELAYS}"}, "writes": {"latency": "latency"}, "inputs": inputs}
    return {"clock": "real", "channels": chans, "stages": stages}


def run_rtnav(seconds: float, tmp: Path, swap: bool, inputs: str) -> dict[str, Any]:
    graph = tmp / "chain.yaml"
    graph.write_text(yaml.safe_dump(chain_graph(inputs), sort_keys=False))
    run_dir = tmp / "rtnav-run"
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "run", str(graph), "--out", str(run_dir),
                             "--duration", str(WARMUP_S + seconds + 2.0)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 30
        while not (run_dir / "run.json").exists():
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError(f"the pipeline did not start: {proc.communicate()[0]}")
            time.sleep(0.05)
        run_id = json.loads((run_dir / "run.json").read_text())["run"]
        ring = Ring.attach(run_id, "latency", wait_s=10)
        samples: list[float] = []
        swap_result: dict[str, Any] = {}
        t_start = time.monotonic()
        count_from = t_start + WARMUP_S
        swap_at = count_from + seconds / 2
        swapper: threading.Thread | None = None
        while time.monotonic() < count_from + seconds:
            if swap and swapper is None and time.monotonic() >= swap_at:
                swapper = threading.Thread(target=lambda: swap_result.update(request(
                    run_dir, {"cmd": "swap", "stage": f"relay{RELAYS // 2}", "impl": "stages.toy:WarmupPassThrough"},
                    timeout=60)))
                swapper.start()
            m = ring.read(timeout=0.2)
            if m is not None and time.monotonic() >= count_from:
                samples.append(float(m.arrays["e2e_us"][0]) / 1e3)
        drops = ring.drops
        ring.close()
        if swapper is not None:
            swapper.join(60)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f"the pipeline failed: {out}")
    summary = json.loads((run_dir / "summary.json").read_text())
    profile = json.loads((run_dir / "profile.json").read_text())["stages"]
    p50, p99 = percentiles(samples)
    res = {"name": "rtnav", "inputs": inputs, "p50_ms": p50, "p99_ms": p99, "frames": len(samples),
           "probe_drops": drops,
           "missed_ticks": profile["source"]["missed_ticks"], "source_hz": profile["source"]["achieved_hz"],
           "supervisor_cpu_pct": summary["supervisor_cpu_pct"],
           "budget_misses": sum(s["budget_misses"] for s in profile.values())}
    if swap:
        res["swap"] = {k: swap_result.get(k) for k in ("ok", "impl", "setup_s", "gap_ms", "error")}
        if swap_result.get("gap_ms") is not None:
            res["swap"]["gap_periods"] = round(swap_result["gap_ms"] * RATE_HZ / 1000, 2)
    return res


# ---- the same chain through multiprocessing.Queue -----------------------------------------------------
def q_source(q_out: Any, start_at: float, end_at: float, out: Any) -> None:
    frame = np.random.default_rng(0).integers(0, 255, SHAPE).astype(np.uint8)
    while time.monotonic() < start_at:
        time.sleep(0.001)
    ticker = Ticker(RATE_HZ, start_at)
    while time.monotonic() < end_at:
        if ticker.wait(0.05):
            q_out.put((time.monotonic_ns(), frame))
    out.put(("missed_ticks", ticker.missed))


def q_relay(q_in: Any, q_out: Any, end_at: float) -> None:
    import queue

    while time.monotonic() < end_at + 1:
        try:
            item = q_in.get(timeout=0.1)
        except queue.Empty:
            continue
        q_out.put(item)


def q_probe(q_in: Any, count_from: float, end_at: float, out: Any) -> None:
    import queue

    samples = []
    while time.monotonic() < end_at + 1:
        try:
            stamp, _frame = q_in.get(timeout=0.1)
        except queue.Empty:
            continue
        if time.monotonic() >= count_from:
            samples.append((time.monotonic_ns() - stamp) / 1e6)
    out.put(("samples", samples))


def run_queue(seconds: float) -> dict[str, Any]:
    queues = [CTX.Queue(maxsize=2) for _ in range(RELAYS + 1)]
    out = CTX.Queue()
    start_at = time.monotonic() + 2.0
    count_from = start_at + WARMUP_S
    end_at = count_from + seconds
    procs = [CTX.Process(target=q_source, args=(queues[0], start_at, end_at, out))]
    procs += [CTX.Process(target=q_relay, args=(queues[i], queues[i + 1], end_at)) for i in range(RELAYS)]
    procs.append(CTX.Process(target=q_probe, args=(queues[RELAYS], count_from, end_at, out)))
    for p in procs:
        p.start()
    got = dict(out.get(timeout=end_at - time.monotonic() + 30) for _ in range(2))
    for p in procs:
        p.join(5)
        if p.is_alive():
            p.terminate()
            p.join(5)
    p50, p99 = percentiles(got["samples"])
    return {"name": "mp.queue", "p50_ms": p50, "p99_ms": p99, "frames": len(got["samples"]),
            "missed_ticks": got["missed_ticks"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.pipeline", description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    ap.add_argument("--seconds", type=float, default=10.0, help="measured seconds per chain (default 10)")
    ap.add_argument("--no-swap", action="store_true", help="skip the hot swap in the RTNav chain")
    ap.add_argument("--inputs", choices=["borrow", "copy"], default="borrow",
                    help="how the RTNav stages take their inputs (default borrow: no copy on read)")
    args = ap.parse_args(argv)
    if args.seconds <= 0:
        print(f"bench.pipeline: --seconds {args.seconds}: expected a positive number", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="rtnav-bench-") as tmp:
        rt = run_rtnav(args.seconds, Path(tmp), swap=not args.no_swap, inputs=args.inputs)
    qu = run_queue(args.seconds)
    ratio = {"queue_over_rtnav_p50": qu["p50_ms"] / rt["p50_ms"], "queue_over_rtnav_p99": qu["p99_ms"] / rt["p99_ms"]}
    if args.json:
        print(json.dumps({"bench": "pipeline", "machine": machine(), "seconds": args.seconds,
                          "stages": RELAYS + 2, "frame_bytes": int(np.prod(SHAPE)), "rate_hz": RATE_HZ,
                          "results": [rt, qu], "ratios": ratio}, indent=1))
        return 0
    m = machine()
    print(f"pipeline benchmark: {RELAYS + 2} stages, {np.prod(SHAPE) / 1e6:.1f} MB frames at {RATE_HZ:g} Hz, "
          f"{args.seconds:g} s measured, inputs {args.inputs}; {m['cpus']} CPUs ({m['cpu']})")
    print(table([rt, qu], [("name", "chain", ""), ("p50_ms", "e2e p50 ms", ".2f"), ("p99_ms", "e2e p99 ms", ".2f"),
                           ("frames", "frames", "d"), ("missed_ticks", "missed ticks", "d"),
                           ("supervisor_cpu_pct", "supervisor CPU %", ".2f")]))
    print(f"mp.queue / rtnav: p50 {ratio['queue_over_rtnav_p50']:.1f}x, p99 {ratio['queue_over_rtnav_p99']:.1f}x")
    if "swap" in rt:
        sw = rt["swap"]
        if sw.get("ok"):
            print(f"hot swap of relay{RELAYS // 2} to {sw['impl']}: setup {sw['setup_s']:.2f} s hidden, output gap "
                  f"{sw['gap_ms']:.1f} ms = {sw['gap_periods']:.2f} periods")
        else:
            print(f"hot swap failed: {sw.get('error')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
