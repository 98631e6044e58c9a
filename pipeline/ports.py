"""Ports: what a stage reads and writes, declared on its class and checked against the graph.

    class Detect(Stage):
        reads = {"obs": Port(arrays={"rgb": Array("uint8", ("H", "W", 3))}, meta=ObsMeta)}
        writes = {"detections": Port(arrays={"boxes": Array("float32", ("K", 4))}, meta=DetectionsMeta)}

A graph maps each port to a channel (`reads: {obs: camera_front}`; a list `reads: [obs]` maps each
port to the channel of the same name). `check_ports` compares every mapped channel with the
declaration: array names, dtypes and shapes, where a shape may use symbols (`H`, `W`, `K`) that are
bound from the stage's params (`Stage.dims`) or by the first channel that uses them, and must then
agree everywhere. The bound symbols reach the stage as `ctx.dims`. A channel the graph leaves
without arrays takes its writer port's, its symbols bound the same way (`pipeline.layouts`). A
port's `meta` schema (a pydantic model) is validated on every message the runner hands the stage
and every one it writes; where it is bounded, it bounds the channel's `meta_max`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from pydantic import BaseModel

from shm import MessageSpec

Dim = int | str  # a fixed size, or a symbol


class PortError(ValueError):
    """A channel does not fit a port; `path` extends the field path (`reads.obs`)."""

    def __init__(self, path: str, message: str):
        super().__init__(message)
        self.path = path


@dataclass(frozen=True)
class Array:
    """One array a port carries. `optional` names a group: its arrays are all there or none are."""

    dtype: str
    shape: tuple[Dim, ...]
    optional: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "dtype", np.dtype(self.dtype).str)
        object.__setattr__(self, "shape", tuple(self.shape))


@dataclass(frozen=True)
class Port:
    """A declared input or output.

    kind: the channel kind it needs (None: either; a ring delivers a list of new messages).
    any_arrays: the port takes whatever arrays the channel holds (a pass-through).
    same_arrays_as: an output port that must carry exactly the arrays of that input port.
    """

    arrays: Mapping[str, Array] = field(default_factory=dict)
    meta: type[BaseModel] | None = None
    kind: Literal["slot", "ring"] | None = "slot"
    required: bool = True
    any_arrays: bool = False
    same_arrays_as: str | None = None

    def only(self, *names: str, required: bool | None = None) -> Port:
        """The same message read for some of its arrays (a reader needs no more than it uses)."""
        return replace(self, arrays={n: self.arrays[n] for n in names},
                       required=self.required if required is None else required)

    def optional(self) -> Port:
        return replace(self, required=False)

    def requiring(self, group: str) -> Port:
        """The same port with the optional arrays of `group` required."""
        return replace(self, arrays={n: replace(a, optional=None) if a.optional == group else a
                                     for n, a in self.arrays.items()})


def _fmt(dtype: str, shape: tuple[Dim, ...]) -> str:
    return f"{np.dtype(dtype).name}[{', '.join(map(str, shape))}]"


class _Binder:
    """Binds shape symbols: from params first, then from the first channel that uses each."""

    def __init__(self, dims: Mapping[str, int]):
        self.dims = dict(dims)
        self.where = {k: "params" for k in dims}

    def match(self, want: tuple[Dim, ...], got: tuple[int, ...], where: str) -> str | None:
        if len(want) != len(got):
            return f"has {len(got)} dimensions, expected {len(want)}"
        new: dict[str, int] = {}
        for w, g in zip(want, got, strict=True):
            if isinstance(w, int):
                if w != g:
                    return "does not match"
                continue
            bound = self.dims.get(w, new.get(w))
            if bound is None:
                new[w] = g
            elif bound != g:
                src = self.where.get(w, where)
                return f"does not match ({w}={bound} from {src})"
        for k, v in new.items():
            self.dims[k], self.where[k] = v, where
        return None


def bind_from(dims: Mapping[str, int], known: list[tuple[Port, Mapping[str, tuple[int, ...]]]]) -> dict[str, int]:
    """The symbols `dims` and the known channels bind (each a port with its channel's array shapes),
    as `check_ports` binds them; what does not fit is left to `check_ports` to report."""
    binder = _Binder(dims)
    for port, shapes in known:
        if port.any_arrays:
            continue
        for name, want in port.arrays.items():
            if name in shapes:
                binder.match(want.shape, shapes[name], "")
    return binder.dims


def check_ports(stage_cls: type, port_decls: tuple[Mapping[str, Port], Mapping[str, Port]],
                reads: Mapping[str, str], writes: Mapping[str, str],
                channels: Mapping[str, tuple[str, MessageSpec]], dims: Mapping[str, int]) -> dict[str, int]:
    """Check a stage's port mapping (its declared (reads, writes) for its params) against the channels
    (name -> (kind, spec)); returns the bound dims.

    Raises PortError naming the port (`reads.obs`) and the first thing that does not fit.
    """
    binder = _Binder(dims)
    name = stage_cls.__name__
    in_ports, out_ports = port_decls
    for field_name, mapping, declared in (("reads", reads, in_ports), ("writes", writes, out_ports)):
        ports = ", ".join(declared) or "none"
        for port in mapping:
            if port not in declared:
                raise PortError(f"{field_name}.{port}", f"{name} has no port {port!r} (its {field_name}: {ports})")
        for port, decl in declared.items():
            if port not in mapping:
                if decl.required:
                    raise PortError(field_name, f"port {port!r} of {name} is not mapped to a channel "
                                                f"(its {field_name}: {ports})")
                continue
            kind, spec = channels[mapping[port]]
            _check_one(decl, kind, spec, binder, f"{field_name}.{port}", f"channel {mapping[port]!r}",
                       output=field_name == "writes")
    for port, decl in out_ports.items():
        if decl.same_arrays_as and port in writes and decl.same_arrays_as in reads:
            _, out_spec = channels[writes[port]]
            _, in_spec = channels[reads[decl.same_arrays_as]]
            if out_spec.arrays != in_spec.arrays:
                raise PortError(f"writes.{port}", f"channel {writes[port]!r} must hold the same arrays as "
                                                  f"channel {reads[decl.same_arrays_as]!r} (port "
                                                  f"{decl.same_arrays_as!r})")
    return binder.dims


def _check_one(decl: Port, kind: str, spec: MessageSpec, binder: _Binder, path: str, channel: str,
               output: bool) -> None:
    if decl.kind is not None and decl.kind != kind:
        raise PortError(path, f"{channel} is a {kind}, the port needs a {decl.kind}")
    if decl.any_arrays:
        return
    have = {a.name: a for a in spec.arrays}
    groups: dict[str, list[bool]] = {}
    for arr_name, want in decl.arrays.items():
        present = arr_name in have
        if want.optional is not None:
            groups.setdefault(want.optional, []).append(present)
            if not present:
                continue
        if not present:
            raise PortError(path, f"{channel} lacks array {arr_name}: {_fmt(want.dtype, want.shape)}")
        got = have[arr_name]
        if got.dtype != want.dtype:
            raise PortError(path, f"{channel} array {arr_name} is {_fmt(got.dtype, got.shape)}, expected "
                                  f"{_fmt(want.dtype, want.shape)}")
        problem = binder.match(want.shape, got.shape, f"{path} {arr_name}")
        if problem:
            raise PortError(path, f"{channel} array {arr_name} is {_fmt(got.dtype, got.shape)}, expected "
                                  f"{_fmt(want.dtype, want.shape)}: {problem}")
    for group, present in groups.items():
        if any(present) and not all(present):
            members = [n for n, a in decl.arrays.items() if a.optional == group]
            raise PortError(path, f"{channel} must hold all of {', '.join(members)} ({group}) or none of them")
    if output:  # a writer fills every array of its channel: one it does not know is an error
        extra = [n for n in have if n not in decl.arrays]
        if extra:
            raise PortError(path, f"{channel} holds arrays the port does not write: {', '.join(extra)}")
