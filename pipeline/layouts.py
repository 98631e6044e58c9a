"""Channel layouts declared once: what a graph file leaves out of a channel comes from its writer's port.

    channels:
      obs: {kind: slot}                       # arrays: the sim's `obs` port, H and W from its params
      detections: {kind: slot, arrays: {boxes: {dtype: float32, shape: [16, 4]}}}  # K = 16: the rest follow

`arrays` left out: the writer port's arrays, in the port's order, each shape symbol bound as the
port check binds it: from the writer's params (`Stage.dims`), else from the other channels the
writer reads or writes. An optional group (`Array(optional="masks")`) is included when a reader's
port requires it. `arrays` given: each array given is taken as written (the port check then
compares it with the port: a mismatch is its one-line error); the port's other arrays are derived
as above, and an optional group is also included when the file gives one of its arrays. A port
that forwards `same_arrays_as` an input takes the arrays of that input's channel; a port taking
`any_arrays` gives none: its channel must declare them.

`meta_max` left out: the worst-case msgpack size of the writer port's meta schema where it is
bounded (`pipeline.metasize`), else 4096. A channel without a writer keeps what it declares.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from pydantic import BaseModel

from pipeline.errors import GraphError
from pipeline.graph import DEFAULT_META_MAX, ArrayDecl, ChannelDecl, Graph
from pipeline.metasize import worst_case_bytes
from pipeline.ports import Array, Port, bind_from
from pipeline.stage import Stage
from shm.layout import MAX_META_BYTES

Loaded = Mapping[str, tuple[type[Stage], BaseModel]]  # stage -> (implementation, validated params)


def _shape(dims: Mapping[str, int], shape: tuple[int | str, ...]) -> list[int] | str:
    """The shape with its symbols bound, or the first unbound symbol."""
    out = []
    for d in shape:
        if isinstance(d, str):
            if d not in dims:
                return d
            d = dims[d]
        out.append(d)
    return out


def _decl(a: Array, shape: list[int]) -> ArrayDecl:
    return ArrayDecl(dtype=np.dtype(a.dtype).name, shape=shape)


class _Deriver:
    def __init__(self, graph: Graph, loaded: Loaded, file: str):
        self.graph, self.file = graph, file
        self.ports = {s: cls.ports(params) for s, (cls, params) in loaded.items()}
        self.params_dims = {s: cls.dims(params) for s, (cls, params) in loaded.items()}
        self.writer = {ch: (s, p) for s, d in graph.stages.items() for p, ch in d.writes.items()
                       if p in self.ports[s][1]}
        self.done: dict[str, dict[str, ArrayDecl]] = {}
        self.given = {ch: dict(cd.arrays) for ch, cd in graph.channels.items() if cd.arrays}

    def writer_port(self, ch: str) -> tuple[str, str, Port]:
        stage, port = self.writer[ch]
        return stage, port, self.ports[stage][1][port]

    def dims_of(self, stage: str) -> dict[str, int]:
        """The symbols the stage's params bind, then the arrays known of its channels (derived, or given)."""
        d = self.graph.stages[stage]
        known = {**self.given, **self.done}
        mapped = [(self.ports[stage][0], d.reads), (self.ports[stage][1], d.writes)]
        return bind_from(self.params_dims[stage], [(decl_ports[p], {n: tuple(a.shape) for n, a in known[ch].items()})
                                                   for decl_ports, mapping in mapped for p, ch in mapping.items()
                                                   if ch in known and p in decl_ports])

    def groups_required(self, ch: str, port: Port) -> set[str]:
        """Optional groups of the writer's `port` that a reader of `ch` requires."""
        out: set[str] = set()
        for s, d in self.graph.stages.items():
            for p, c in d.reads.items():
                rd = self.ports[s][0].get(p)
                if c != ch or rd is None or rd.any_arrays:
                    continue
                out |= {port.arrays[n].optional for n, a in rd.arrays.items()
                        if a.optional is None and n in port.arrays and port.arrays[n].optional is not None}
        return out  # type: ignore[return-value]

    def derive(self, ch: str, final: bool) -> dict[str, ArrayDecl] | None:
        """The channel's arrays, or None while a symbol (or the forwarded channel) is not known yet;
        `final`: raise the one-line error instead."""
        given = self.graph.channels[ch].arrays
        stage, port, decl = self.writer_port(ch)
        where = f"channels.{ch}.arrays"
        if decl.any_arrays:
            if given is not None:
                return dict(given)
            src = self.graph.stages[stage].reads.get(decl.same_arrays_as or "")
            if src is None:
                raise GraphError(self.file, where, f"not declared and stages.{stage}.writes.{port} takes any arrays: "
                                                   "declare them")
            if src in self.done:
                return dict(self.done[src])
            if final:
                raise GraphError(self.file, where, f"not declared and stages.{stage}.writes.{port} carries the arrays "
                                                   f"of channel {src!r}, whose arrays are not known: declare them")
            return None
        given = dict(given or {})
        dims = self.dims_of(stage)
        groups = self.groups_required(ch, decl) | {a.optional for n, a in decl.arrays.items()
                                                  if a.optional is not None and n in given}
        out: dict[str, ArrayDecl] = {}
        for name, a in decl.arrays.items():
            if a.optional is not None and a.optional not in groups:
                continue
            if name in given:
                out[name] = given[name]
                continue
            shape = _shape(dims, a.shape)
            if isinstance(shape, str):
                if not final:
                    return None
                what = "not declared" if not given else f"{name} not declared"
                raise GraphError(self.file, where, f"{what} and stages.{stage}.writes.{port}'s {name} shape "
                                                   f"[{', '.join(map(str, a.shape))}] has {shape} unbound: declare "
                                                   "the arrays or set the param")
            out[name] = _decl(a, shape)
        out.update({n: a for n, a in given.items() if n not in out})  # the port check names what it does not write
        return out


def derive_layouts(graph: Graph, loaded: Loaded, file: str) -> Graph:
    """The graph with every channel's `arrays` and `meta_max` filled in (see the module's rules);
    `loaded` holds every stage's implementation and params. Raises GraphError for a layout that
    cannot be derived."""
    dv = _Deriver(graph, loaded, file)
    pending = []
    for ch, cd in graph.channels.items():
        if ch in dv.writer:
            pending.append(ch)
        else:  # no writer (or one the port check refuses): what the file declares
            dv.done[ch] = dict(cd.arrays or {})
    while pending:  # a channel may wait for another: its writer's symbols, or the arrays it forwards
        derived = {}
        for ch in pending:
            got = dv.derive(ch, final=False)
            if got is not None:
                derived[ch] = got
        if not derived:
            dv.derive(pending[0], final=True)  # raises the error naming what is missing
        dv.done.update(derived)
        pending = [ch for ch in pending if ch not in derived]
    channels = {ch: cd.model_copy(update={"arrays": dv.done[ch], "meta_max": _meta_max(dv, ch, cd, file)})
                for ch, cd in graph.channels.items()}
    return graph.model_copy(update={"channels": channels})


def _meta_max(dv: _Deriver, ch: str, cd: ChannelDecl, file: str) -> int:
    if cd.meta_max is not None:
        return cd.meta_max
    if ch not in dv.writer:
        return DEFAULT_META_MAX
    stage, port, decl = dv.writer_port(ch)
    worst = worst_case_bytes(decl.meta) if decl.meta is not None else None
    if worst is None:
        return DEFAULT_META_MAX
    if worst > MAX_META_BYTES:
        raise GraphError(file, f"channels.{ch}.meta_max", f"not declared and the worst case of stages.{stage}.writes."
                                                          f"{port}'s meta ({decl.meta.__name__}) is {worst} bytes, "
                                                          f"over the limit of {MAX_META_BYTES}: bound it tighter")
    return worst


def check_meta_budget(graph: Graph, stage: str, out_ports: Mapping[str, Port], file: str) -> None:
    """Refuse a channel the stage writes whose `meta_max` is below its port's meta worst case."""
    for port, ch in graph.stages[stage].writes.items():
        decl = out_ports.get(port)
        meta_max = graph.channels[ch].meta_max
        if decl is None or decl.meta is None or meta_max is None:
            continue
        worst = worst_case_bytes(decl.meta)
        if worst is not None and meta_max < worst:
            raise GraphError(file, f"channels.{ch}.meta_max", f"{meta_max} bytes is below the worst case of stages."
                                                              f"{stage}.writes.{port}'s meta ({decl.meta.__name__}): "
                                                              f"{worst} bytes")
