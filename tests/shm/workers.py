"""Process bodies for the multiprocess transport tests (importable by spawned children)."""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from shm import ArraySpec, MessageSpec, Ring, Slot

IMG_SHAPE = (256, 1024)  # 256 KiB: large enough that a copy takes long enough to be torn


def pattern_spec(img_shape: tuple[int, ...] = IMG_SHAPE) -> MessageSpec:
    return MessageSpec((ArraySpec("img", "uint8", img_shape), ArraySpec("tag", "int64", (2,))), meta_max=64)


def pattern(seq: int, img_shape: tuple[int, ...] = IMG_SHAPE) -> dict[str, np.ndarray]:
    return {"img": np.full(img_shape, (seq * 31) % 251, np.uint8), "tag": np.array([seq, ~seq], np.int64)}


def consistent(seq: int, meta: Any, arrays: dict[str, np.ndarray]) -> bool:
    """Every part of the message says the same sequence number: nothing was torn."""
    img = arrays["img"]
    return (meta == {"seq": seq} and int(arrays["tag"][0]) == seq and int(arrays["tag"][1]) == ~seq
            and bool((img == (seq * 31) % 251).all()))


def write_pattern(kind: str, run: str, channel: str, seconds: float, create: bool = False,
                  img_shape: tuple[int, ...] = IMG_SHAPE, depth: int = 3) -> None:
    """Write pattern messages as fast as possible for `seconds` (optionally creating the channel)."""
    spec = pattern_spec(img_shape)
    if create:
        chan = (Slot.create(run, channel, spec, cells=depth) if kind == "slot"
                else Ring.create(run, channel, spec, depth=depth))
    else:
        chan = (Slot.attach(run, channel, spec, wait_s=5) if kind == "slot"
                else Ring.attach(run, channel, spec, reader=False, wait_s=5))
    images = {v: np.full(img_shape, v, np.uint8) for v in range(251)}  # no fill inside the timed loop
    seq = chan.seg.published()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        seq += 1
        arrays = {"img": images[(seq * 31) % 251], "tag": np.array([seq, ~seq], np.int64)}
        chan.write(arrays, {"seq": seq}, timeout=5.0) if kind == "ring" else chan.write(arrays, {"seq": seq})
    chan.close()


def hold_loan_forever(run: str, channel: str, complete: int, ready_path: str) -> None:
    """Create a slot, publish `complete` messages, then stop mid-write inside a loan (to be killed)."""
    s = Slot.create(run, channel, pattern_spec(), cells=3)
    for seq in range(1, complete + 1):
        s.write(pattern(seq), {"seq": seq})
    with s.loan() as loan:
        loan.arrays["img"][: IMG_SHAPE[0] // 2] = 0xEE
        with open(ready_path, "w") as f:
            f.write(str(os.getpid()))
        time.sleep(60)


def verify_reader(kind: str, run: str, channel: str, mode: str, stop_at: float, out: Any) -> None:
    """Read until `stop_at` (monotonic) and report counts of good, torn and out-of-order reads."""
    spec = pattern_spec()
    chan = Slot.attach(run, channel, spec, wait_s=5) if kind == "slot" else Ring.attach(run, channel, spec,
                                                                                       wait_s=5)
    stats = {"good": 0, "torn": 0, "out_of_order": 0, "invalidated": 0, "gaps": 0, "drops": 0}
    last = 0
    while time.monotonic() < stop_at:
        if kind == "ring":
            m = chan.read(timeout=0.05)
            if m is None:
                continue
            seq, meta, arrays = m.seq, m.meta, m.arrays
        elif mode == "borrow":
            if not chan.wait(last, 0.05):
                continue
            with chan.borrow(newer_than=last) as b:
                if b is None:
                    continue
                seq, meta = b.seq, b.meta
                ok = consistent(seq, meta, b.arrays)
            if not b.valid:
                stats["invalidated"] += 1  # reported as such: the reader knows to drop it
                continue
            arrays = None
        else:
            if not chan.wait(last, 0.05):
                continue
            m = chan.read(newer_than=last)
            if m is None:
                continue
            seq, meta, arrays = m.seq, m.meta, m.arrays
        if arrays is not None:
            ok = consistent(seq, meta, arrays)
        stats["good" if ok else "torn"] += 1
        if seq <= last:
            stats["out_of_order"] += 1
        elif seq > last + 1:  # the ring reader attached before the first message
            stats["gaps"] += seq - last - 1
        last = seq
    if kind == "ring":
        stats["drops"] = chan.drops
    chan.close()
    out.put(stats)
