"""The pipeline's own messages in an MCAP file, exactly: one MCAP channel per pipeline channel.

Each pipeline channel `C` is recorded on topic `/rtnav/raw/C` with the schema `rtnav.Message`
(encoding `rtnav.layout+json`: the channel's kind, arrays and meta_max, so a replay can create the
channel again) and message encoding `rtnav.msgpack`: a msgpack array
`[1, seq, write_ns, sim_time, frame_id, meta, [array bytes, in the layout's order]]`, where `meta`
is the msgpack of the message's meta exactly as the transport packs it (None when it has none), and
a bool array's bytes are its bits (`np.packbits`: 8 times fewer bytes to compress; unpacked exactly).
Nothing here knows what a channel carries: the typed Foxglove topics beside it are `convert`'s.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from shm import ArraySpec, MessageSpec
from shm.cell import Message

SCHEMA_NAME = "rtnav.Message"
SCHEMA_ENCODING = "rtnav.layout+json"
MESSAGE_ENCODING = "rtnav.msgpack"
TOPIC_PREFIX = "/rtnav/raw/"
VERSION = 1


class RawFormatError(ValueError):
    """A raw message or layout that this module did not write (a garbled or foreign file)."""


@dataclass(frozen=True)
class Layout:
    """What a pipeline channel holds: enough to create it again."""

    channel: str
    kind: str  # slot or ring
    arrays: tuple[ArraySpec, ...]
    meta_max: int

    def spec(self) -> MessageSpec:
        return MessageSpec(self.arrays, meta_max=self.meta_max)

    def arrays_decl(self) -> dict[str, dict[str, Any]]:
        """The arrays as a graph file declares them (`{name: {dtype, shape}}`)."""
        return {a.name: {"dtype": np.dtype(a.dtype).name, "shape": list(a.shape)} for a in self.arrays}


def topic_of(channel: str) -> str:
    return TOPIC_PREFIX + channel


def layout_bytes(channel: str, kind: str, spec: MessageSpec) -> bytes:
    doc = {"version": VERSION, "channel": channel, "kind": kind, "meta_max": spec.meta_max,
           "arrays": [{"name": a.name, "dtype": np.dtype(a.dtype).str, "shape": list(a.shape)} for a in spec.arrays]}
    return json.dumps(doc).encode()


def parse_layout(data: bytes) -> Layout:
    try:
        doc = json.loads(data)
        arrays = tuple(ArraySpec(a["name"], np.dtype(a["dtype"]).str, tuple(int(d) for d in a["shape"]))
                       for a in doc["arrays"])
        layout = Layout(str(doc["channel"]), str(doc["kind"]), arrays, int(doc["meta_max"]))
    except (ValueError, KeyError, TypeError) as exc:
        raise RawFormatError(f"a {SCHEMA_NAME} schema that does not parse ({exc})") from None
    if layout.kind not in ("slot", "ring"):
        raise RawFormatError(f"channel {layout.channel!r}: kind {layout.kind!r}, expected slot or ring")
    return layout


def encode(seq: int, write_ns: int, sim_time: float, frame_id: int, meta: Any,
           arrays: Mapping[str, np.ndarray], layout: tuple[ArraySpec, ...]) -> bytes:
    """The raw message; `arrays` must hold every array of `layout` (as the channel delivered them)."""
    blob = None if meta is None else msgpack.packb(meta, use_bin_type=True)
    data = [_pack(np.asarray(arrays[a.name]), a) for a in layout]
    return msgpack.packb([VERSION, int(seq), int(write_ns), float(sim_time), int(frame_id), blob, data],
                         use_bin_type=True)


def _pack(arr: np.ndarray, a: ArraySpec) -> bytes:
    if np.dtype(a.dtype) == np.bool_:
        return np.packbits(arr.reshape(-1)).tobytes()
    return np.ascontiguousarray(arr).tobytes()


def _unpack(chunk: bytes, a: ArraySpec) -> np.ndarray:
    dt = np.dtype(a.dtype)
    n = int(np.prod(a.shape, dtype=np.int64))
    want = (n + 7) // 8 if dt == np.bool_ else dt.itemsize * n
    if len(chunk) != want:
        raise RawFormatError(f"array {a.name}: {len(chunk)} bytes, expected {want} for {a.shape} of {dt.name}")
    if dt == np.bool_:
        return np.unpackbits(np.frombuffer(chunk, np.uint8), count=n).view(np.bool_).reshape(a.shape)
    return np.frombuffer(chunk, dt).reshape(a.shape)


def decode(data: bytes, layout: tuple[ArraySpec, ...]) -> Message:
    try:
        version, seq, write_ns, sim_time, frame_id, blob, chunks = msgpack.unpackb(data, raw=False)
    except (ValueError, TypeError, msgpack.UnpackException) as exc:
        raise RawFormatError(f"a raw message that does not parse ({exc})") from None
    if version != VERSION or len(chunks) != len(layout):
        raise RawFormatError(f"a raw message of version {version} with {len(chunks)} arrays, expected version "
                             f"{VERSION} with {len(layout)}")
    arrays = {a.name: _unpack(chunk, a) for a, chunk in zip(layout, chunks, strict=True)}
    meta = None if blob is None else msgpack.unpackb(blob, raw=False)
    return Message(seq, write_ns, sim_time, frame_id, meta, arrays)
