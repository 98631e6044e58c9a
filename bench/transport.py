"""Transport benchmark: one-way latency and sustained rate of shm against the usual IPC choices.

    python -m bench.transport [--json] [--seconds S]

For a 1.2 MB and a 2.4 MB message, with the writer paced at 30 Hz (the real workload) and at full
speed, side by side in one run: `slot.read` (writer copies in, reader copies out), `slot.borrow`
(writer fills a loaned cell, reader gets views: nothing is copied), `ring` (copy in, copy out),
`mp.queue`, `mp.pipe`, `zmq` (PUSH/PULL over ipc://, zero-copy send), and `memcpy`, a plain numpy
copy of the same bytes in one process: the physical limit of any copying transport.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing as mp
import os
import sys
import tempfile
import time
from typing import Any

import numpy as np

from bench import transport_peers as peers
from bench.stats import machine, percentiles, table
from shm import Ring, Slot, sweep_stale

CTX = mp.get_context("spawn")
SIZES = (1_228_800, 2_457_600)
MODES = ("30hz", "max")
WARMUP_S = 0.5
SPAWN_S = 1.5  # a spawned Python child needs about a second to import numpy and attach


def run_memcpy(nbytes: int, mode: str, seconds: float) -> dict[str, Any]:
    frame = peers.make_frame(peers.message_spec(nbytes))
    dst = {k: np.empty_like(v) for k, v in frame.items()}
    samples = []
    end = time.monotonic() + seconds
    k = 0
    t0 = time.monotonic()
    while time.monotonic() < end:
        if mode == "30hz":
            delay = t0 + k * peers.PERIOD_30HZ - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        k += 1
        a = time.perf_counter_ns()
        for name, src in frame.items():
            np.copyto(dst[name], src)
        samples.append((time.perf_counter_ns() - a) / 1e3)
    p50, p99 = percentiles(samples)
    return {"p50_us": p50, "p99_us": p99, "rate_hz": len(samples) / seconds, "messages": len(samples),
            "torn": 0}


def run_wake_floor(mode: str, seconds: float, run: str) -> dict[str, Any]:
    """Bare semaphore post to wake-up between two processes: what any blocking reader pays."""
    import mmap

    import posix_ipc

    sem_name, stamp_name = f"/rtnav.{run}.floor.s.{os.getpid()}", f"/rtnav.{run}.floor"
    sem = posix_ipc.Semaphore(sem_name, posix_ipc.O_CREX, mode=0o600)
    seg = posix_ipc.SharedMemory(stamp_name, posix_ipc.O_CREX, mode=0o600, size=8)
    mm = mmap.mmap(seg.fd, 8)
    seg.close_fd()
    try:
        start_at = time.monotonic() + SPAWN_S
        end_at = start_at + WARMUP_S + seconds
        p = CTX.Process(target=peers.post_semaphore, args=(sem_name, stamp_name, mode, start_at, end_at))
        p.start()
        got = peers.wait_semaphore(sem, mm, int((start_at + WARMUP_S) * 1e9), end_at)
        p.join(5)
    finally:
        mm.close()
        sem.unlink()
        sem.close()
        posix_ipc.unlink_shared_memory(stamp_name)
    p50, p99 = percentiles(got.latencies_us)
    return {"mode": mode, "p50_us": p50, "p99_us": p99}


def run_case(name: str, nbytes: int, mode: str, seconds: float, run: str) -> dict[str, Any]:
    if name == "memcpy":
        return run_memcpy(nbytes, mode, seconds)
    spec = peers.message_spec(nbytes)
    start_at = time.monotonic() + SPAWN_S
    end_at = start_at + WARMUP_S + seconds
    count_from = int((start_at + WARMUP_S) * 1e9)
    args = (nbytes, mode, start_at, end_at)
    with contextlib.ExitStack() as stack:
        if name in ("slot.read", "slot.borrow"):
            chan = stack.enter_context(Slot.create(run, "bench", spec, cells=3))
            target, targs = peers.write_slot, (run, *args, name == "slot.borrow")
            reader = lambda: peers.read_slot(chan, name == "slot.borrow", count_from, end_at)  # noqa: E731
        elif name == "ring":
            chan = stack.enter_context(Ring.create(run, "bench", spec, depth=8))
            rchan = Ring.attach(run, "bench", spec)
            stack.callback(rchan.close)
            target, targs = peers.write_ring, (run, *args)
            reader = lambda: peers.read_ring(rchan, count_from, end_at)  # noqa: E731
        elif name == "mp.queue":
            q = CTX.Queue(maxsize=4)
            target, targs = peers.write_queue, (q, *args)
            reader = lambda: peers.read_queue(q, count_from, end_at)  # noqa: E731
        elif name == "mp.pipe":
            rconn, wconn = CTX.Pipe(duplex=False)
            target, targs = peers.write_pipe, (wconn, *args)
            reader = lambda: peers.read_pipe(rconn, count_from, end_at)  # noqa: E731
        elif name == "zmq":
            import zmq

            path = os.path.join(tempfile.gettempdir(), f"rtnav-bench-{os.getpid()}.ipc")
            zctx = zmq.Context()
            sock = zctx.socket(zmq.PULL)
            sock.setsockopt(zmq.RCVHWM, 4)
            sock.setsockopt(zmq.LINGER, 0)
            sock.bind(f"ipc://{path}")
            stack.callback(lambda: (sock.close(), zctx.term(), os.path.exists(path) and os.unlink(path)))
            target, targs = peers.write_zmq, (f"ipc://{path}", *args)
            reader = lambda: peers.read_zmq(sock, spec, count_from, end_at)  # noqa: E731
        else:
            raise ValueError(name)
        writer = CTX.Process(target=target, args=targs, daemon=True)
        writer.start()
        try:
            got = reader()
        finally:
            writer.join(5)
            if writer.is_alive():  # a writer blocked on a full queue the reader stopped draining
                writer.terminate()
                writer.join(5)
    p50, p99 = percentiles(got.latencies_us)
    out = {"p50_us": p50, "p99_us": p99, "rate_hz": got.rate_hz(), "messages": len(got.latencies_us),
           "torn": got.torn}
    if name == "slot.borrow":
        out["invalidated"] = got.invalidated
    return out


CASES = ("memcpy", "slot.read", "slot.borrow", "ring", "mp.queue", "mp.pipe", "zmq")
WRITER = {"memcpy": "-", "slot.read": "write()", "slot.borrow": "loan()", "ring": "write()",
          "mp.queue": "put()", "mp.pipe": "send()", "zmq": "send(copy=False)"}


def ratios(results: list[dict[str, Any]], sizes: list[int], modes: list[str]) -> list[dict[str, Any]]:
    """The target comparisons, per size and mode (lower latency is better: ratio = them / us)."""
    by = {(r["name"], r["bytes"], r["mode"]): r for r in results}
    out = []
    for size in sizes:
        for mode in modes:
            def p50(n: str, s: int = size, m: str = mode) -> float:
                return by[(n, s, m)]["p50_us"]
            out.append({"bytes": size, "mode": mode,
                        "zmq_over_borrow": p50("zmq") / p50("slot.borrow"),
                        "zmq_over_read": p50("zmq") / p50("slot.read"),
                        "queue_over_read": p50("mp.queue") / p50("slot.read"),
                        "read_over_memcpy": p50("slot.read") / p50("memcpy")})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.transport", description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    ap.add_argument("--seconds", type=float, default=2.0, help="measured seconds per case (default 2)")
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)),
                    help="message sizes in bytes, comma-separated (above 1.3 MB adds a depth image)")
    ap.add_argument("--modes", default=",".join(MODES), help="writer modes: 30hz, max or both")
    args = ap.parse_args(argv)
    if args.seconds <= 0:
        print(f"bench.transport: --seconds {args.seconds}: expected a positive number", file=sys.stderr)
        return 2
    try:
        sizes = [int(x) for x in args.sizes.split(",")]
    except ValueError:
        print(f"bench.transport: --sizes {args.sizes!r}: expected integers", file=sys.stderr)
        return 2
    modes = args.modes.split(",")
    if any(s not in SIZES for s in sizes) or any(m not in MODES for m in modes):
        print(f"bench.transport: --sizes must be among {SIZES} and --modes among {MODES}", file=sys.stderr)
        return 2
    run = f"bench{os.getpid()}"
    sweep_stale()
    results = []
    for size in sizes:
        for mode in modes:
            for name in CASES:
                if not args.json:
                    print(f"  {name:<12} {size / 1e6:.1f} MB {mode:<5} ...", file=sys.stderr, flush=True)
                r = run_case(name, size, mode, args.seconds, run)
                results.append({"name": name, "bytes": size, "mode": mode, "writer": WRITER[name], **r})
    rat = ratios(results, sizes, modes)
    floors = [run_wake_floor(mode, args.seconds, run) for mode in modes]
    if args.json:
        print(json.dumps({"bench": "transport", "machine": machine(), "seconds_per_case": args.seconds,
                          "results": results, "ratios": rat, "wake_floor": floors}, indent=1))
        return 0
    memcpy = {(r["bytes"], r["mode"]): r["p50_us"] for r in results if r["name"] == "memcpy"}
    for r in results:
        r["mb"] = r["bytes"] / 1e6
        r["x_memcpy"] = r["p50_us"] / memcpy[(r["bytes"], r["mode"])]
    m = machine()
    print(f"transport benchmark: {m['cpus']} CPUs ({m['cpu']}), {args.seconds:g} s per case, "
          "one-way latency from the writer's stamp to data usable by the reader")
    print(table(results, [("name", "case", ""), ("mb", "MB", ".1f"), ("mode", "writer", ""),
                          ("writer", "writes with", ""), ("p50_us", "p50 us", ".0f"),
                          ("p99_us", "p99 us", ".0f"), ("x_memcpy", "p50/memcpy", ".1f"),
                          ("rate_hz", "rate Hz", ".0f"), ("torn", "torn", "d")]))
    print()
    for r in rat:
        r["mb"] = r["bytes"] / 1e6
    print(table(rat, [("mb", "MB", ".1f"), ("mode", "writer", ""),
                      ("zmq_over_borrow", "zmq/borrow", ".1f"), ("zmq_over_read", "zmq/read", ".1f"),
                      ("queue_over_read", "queue/read", ".1f"), ("read_over_memcpy", "read/memcpy", ".1f")]))
    print()
    print("floor of any blocking reader, a bare semaphore post -> wake-up (no payload): " + ", ".join(
        f"{f['mode']} p50 {f['p50_us']:.0f} us, p99 {f['p99_us']:.0f} us" for f in floors))
    return 0


if __name__ == "__main__":
    sys.exit(main())
