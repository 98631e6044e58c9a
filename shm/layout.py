"""Message specs and the byte layout of one message cell.

A cell is a fixed-size block: a 64-byte header, the msgpack metadata area (declared maximum size),
then each declared array at a 64-byte aligned offset. Every message on a channel has the same
layout, so a writer and its readers agree on offsets without any negotiation.
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from shm.errors import MessageError, SpecError

MAX_ARRAYS = 16
MAX_NDIM = 6
MAX_META_BYTES = 1 << 20
MAX_MESSAGE_BYTES = 1 << 30
ALIGN = 64
NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,31}$")
SUPPORTED_DTYPES = frozenset(
    np.dtype(d).str
    for d in ("bool", "uint8", "int8", "uint16", "int16", "uint32", "int32", "uint64", "int64",
              "float16", "float32", "float64")
)

# Cell header: lock (seqlock version), seq, write_ns, sim_time, frame_id, meta_len, payload_bytes, spare.
CELL_HEADER = struct.Struct("<QQQdqQQQ")
CELL_HEADER_BYTES = 64
LOCK_OFFSET = 0
assert CELL_HEADER.size == CELL_HEADER_BYTES


def align_up(n: int, to: int = ALIGN) -> int:
    return (n + to - 1) // to * to


@dataclass(frozen=True)
class ArraySpec:
    """One named array of a message: fixed dtype and shape."""

    name: str
    dtype: str
    shape: tuple[int, ...]

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not NAME_RE.match(self.name):
            raise SpecError(f"array name {self.name!r}: expected an identifier of at most 32 characters")
        try:
            dt = np.dtype(self.dtype)
        except TypeError as exc:
            raise SpecError(f"array {self.name!r}: unknown dtype {self.dtype!r}") from exc
        if dt.str not in SUPPORTED_DTYPES:
            raise SpecError(f"array {self.name!r}: dtype {self.dtype!r} is not supported "
                            f"(expected bool, (u)int8-64 or float16-64)")
        object.__setattr__(self, "dtype", dt.str)
        shape = tuple(self.shape)
        if len(shape) > MAX_NDIM or not all(isinstance(d, int) and d >= 1 for d in shape):
            raise SpecError(f"array {self.name!r}: shape {shape!r} must be at most {MAX_NDIM} "
                            "positive integers")
        object.__setattr__(self, "shape", shape)

    @property
    def nbytes(self) -> int:
        return math.prod(self.shape) * np.dtype(self.dtype).itemsize  # Python ints: no overflow


@dataclass(frozen=True)
class MessageSpec:
    """What every message on a channel holds: named arrays plus a bounded msgpack metadata blob."""

    arrays: tuple[ArraySpec, ...] = ()
    meta_max: int = 4096

    def __post_init__(self) -> None:
        arrays = tuple(self.arrays)
        object.__setattr__(self, "arrays", arrays)
        if len(arrays) > MAX_ARRAYS:
            raise SpecError(f"{len(arrays)} arrays: at most {MAX_ARRAYS} per message")
        names = [a.name for a in arrays]
        if len(set(names)) != len(names):
            raise SpecError(f"array names {names!r} are not unique")
        if not isinstance(self.meta_max, int) or not 0 <= self.meta_max <= MAX_META_BYTES:
            raise SpecError(f"meta_max {self.meta_max!r}: expected an integer in [0, {MAX_META_BYTES}]")
        if sum(a.nbytes for a in arrays) > MAX_MESSAGE_BYTES:
            raise SpecError(f"message of {sum(a.nbytes for a in arrays)} bytes is over "
                            f"{MAX_MESSAGE_BYTES} bytes")

    def to_dict(self) -> dict[str, Any]:
        return {
            "arrays": [{"name": a.name, "dtype": a.dtype, "shape": list(a.shape)} for a in self.arrays],
            "meta_max": self.meta_max,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> MessageSpec:
        try:
            arrays = tuple(ArraySpec(a["name"], a["dtype"], tuple(a["shape"])) for a in d["arrays"])
            return cls(arrays=arrays, meta_max=d["meta_max"])
        except (KeyError, TypeError) as exc:
            raise SpecError(f"malformed message spec {dict(d)!r}") from exc


@dataclass(frozen=True)
class CellLayout:
    """Byte offsets of the parts of one cell, derived from a spec."""

    spec: MessageSpec
    meta_offset: int
    array_offsets: tuple[int, ...]
    size: int
    payload_bytes: int

    @classmethod
    def of(cls, spec: MessageSpec) -> CellLayout:
        meta_offset = CELL_HEADER_BYTES
        off = align_up(meta_offset + spec.meta_max)
        offsets = []
        for a in spec.arrays:
            offsets.append(off)
            off = align_up(off + a.nbytes)
        return cls(spec, meta_offset, tuple(offsets), align_up(max(off, CELL_HEADER_BYTES), 4096),
                   sum(a.nbytes for a in spec.arrays))

    def views(self, buf: memoryview | np.ndarray, base: int, writable: bool) -> dict[str, np.ndarray]:
        """numpy views of the arrays of the cell that starts at byte `base` of `buf`."""
        out = {}
        for a, off in zip(self.spec.arrays, self.array_offsets, strict=True):
            v = np.frombuffer(buf, dtype=a.dtype, count=math.prod(a.shape),
                              offset=base + off).reshape(a.shape)
            if not writable:
                v.flags.writeable = False
            out[a.name] = v
        return out

    def check_arrays(self, arrays: Mapping[str, Any], channel: str) -> dict[str, np.ndarray]:
        """Validate a message's arrays against the spec before any byte is written."""
        want = {a.name for a in self.spec.arrays}
        got = set(arrays)
        if got != want:
            missing, extra = sorted(want - got), sorted(got - want)
            raise MessageError(f"channel {channel!r}: arrays missing {missing}, unexpected {extra}")
        out = {}
        for a in self.spec.arrays:
            v = arrays[a.name]
            if not isinstance(v, np.ndarray):
                raise MessageError(f"channel {channel!r}: array {a.name!r} is a {type(v).__name__}, "
                                   "expected a numpy array")
            if v.dtype.str != a.dtype or v.shape != a.shape:
                raise MessageError(f"channel {channel!r}: array {a.name!r} is {v.dtype.str}{list(v.shape)}, "
                                   f"expected {a.dtype}{list(a.shape)}")
            out[a.name] = v
        return out

    def pack_meta(self, meta: Any, channel: str) -> bytes:
        """msgpack bytes of `meta`, refused if over the declared maximum."""
        if meta is None:
            return NONE_META
        try:
            blob = msgpack.packb(meta, use_bin_type=True)
        except (TypeError, ValueError, OverflowError) as exc:
            raise MessageError(f"channel {channel!r}: metadata is not msgpack-serialisable: {exc}") from exc
        if len(blob) > self.spec.meta_max:
            raise MessageError(f"channel {channel!r}: metadata is {len(blob)} bytes, over the declared "
                               f"maximum of {self.spec.meta_max}")
        return blob


NONE_META = msgpack.packb(None)  # the common case, packed once


def unpack_meta(blob: bytes) -> Any:
    return None if blob == NONE_META or not blob else msgpack.unpackb(blob, raw=False)
