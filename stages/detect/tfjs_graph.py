"""Run a TF.js graph model (model.json + weight shards) on PyTorch: no TensorFlow and no Node at run time.

`GraphModel.load` parses the GraphDef topology and the weights manifest and compiles every node once
into a closure; `run` executes only the subgraph the requested outputs need, in topological order,
under `torch.inference_mode()`, freeing each intermediate after its last use.

Layout: TF graphs are NHWC. Rank-4 float inputs are permuted to NCHW once (a view: memory stays
NHWC, i.e. torch's channels_last) and every value carries an `nchw` flag; convs, pools, resizes,
element-wise ops, spatial means and channel concats work on NCHW directly, every other op sees the
TF layout. Outputs are returned in the TF.js layouts.

Semantics follow the TF kernels as TF.js implements them: SAME padding puts the odd pixel at the
bottom/right, max-pool pads with -inf, ResizeBilinear implements the legacy (`src = dst * in/out`),
align_corners and half_pixel_centers modes by hand, FloorDiv/FloorMod floor, TopKV2 breaks ties
by the lower index, StridedSlice honours all five masks.

Limits (a UserError at load names the node): NHWC only; conv filters and biases must be
constants; GatherV2 with batch_dims 0; TopKV2 always returns its values sorted. Numerics are
float32 like TF.js, but convs accumulate in another order (oneDNN vs TF.js's loops), so outputs
agree to float32 rounding grown through the net, not bit for bit.
"""

from __future__ import annotations

import base64
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from pipeline.errors import UserError

Value = tuple[torch.Tensor, bool]  # (tensor, nchw): nchw means a rank-4 NHWC tensor held permuted to NCHW
OpFn = Callable[[list[Value]], list[Value]]

_DTYPES = {"DT_FLOAT": torch.float32, "DT_INT32": torch.int32, "DT_BOOL": torch.bool, "DT_INT64": torch.int64,
           "DT_HALF": torch.float16, "DT_DOUBLE": torch.float64, "DT_UINT8": torch.uint8}
_NHWC_TO_NCHW_AXIS = (0, 2, 3, 1)  # TF axis -> axis of the NCHW view
_PASS_THROUGH = ("Identity", "Snapshot", "StopGradient")


@dataclass
class _Node:
    name: str
    op: str
    inputs: list[tuple[str, int]]
    attr: dict


@dataclass
class _Plan:
    consts: list[tuple[int, list[Value]]]
    feeds: list[tuple[str, int, torch.dtype, tuple[int, ...] | None]]  # feed key, slot, dtype, declared shape
    steps: list[tuple[OpFn, list[tuple[int, int]], int, tuple[int, ...]]]  # fn, input (slot, index)s, slot, frees
    names: list[str]  # node of each step, for error messages
    outputs: list[tuple[str, int, int]]  # name, slot, index


class _CompileError(Exception):
    """An unsupported attribute of one node; GraphModel turns it into a UserError naming the file."""


# ---------------------------------------------------------------- attr decoding (TF.js JSON of AttrValue)

def _a_str(attr: dict, key: str, default: str | None = None) -> str | None:
    v = attr.get(key)
    return base64.b64decode(v["s"]).decode() if v and "s" in v else default


def _a_int(attr: dict, key: str, default: int = 0) -> int:
    v = attr.get(key)
    return int(v["i"]) if v and "i" in v else default


def _a_float(attr: dict, key: str, default: float = 0.0) -> float:
    v = attr.get(key)
    return float(v["f"]) if v and "f" in v else default


def _a_bool(attr: dict, key: str, default: bool = False) -> bool:
    v = attr.get(key)
    return bool(v["b"]) if v and "b" in v else default


def _a_ints(attr: dict, key: str, default: Sequence[int] = ()) -> list[int]:
    v = attr.get(key)
    if not v or "list" not in v:
        return list(default)
    return [int(i) for i in v["list"].get("i", [])]


def _a_strs(attr: dict, key: str) -> list[str]:
    v = attr.get(key)
    if not v or "list" not in v:
        return []
    return [base64.b64decode(s).decode() for s in v["list"].get("s", [])]


def _a_type(attr: dict, key: str, default: str = "DT_FLOAT") -> str:
    v = attr.get(key)
    return v["type"] if v and "type" in v else default


def _torch_dtype(name: str) -> torch.dtype:
    if name not in _DTYPES:
        raise _CompileError(f"unsupported dtype {name}")
    return _DTYPES[name]


# ---------------------------------------------------------------- layout helpers

def _tf(v: Value) -> torch.Tensor:
    """The tensor in TF layout."""
    t, nchw = v
    return t.permute(0, 2, 3, 1) if nchw else t


def _as_nchw(v: Value) -> torch.Tensor:
    """A rank-4 value in NCHW."""
    t, nchw = v
    if nchw:
        return t
    if t.dim() != 4:
        raise ValueError(f"expected a rank-4 tensor, got shape {tuple(t.shape)}")
    return t.permute(0, 3, 1, 2)


def _lift(t: torch.Tensor) -> torch.Tensor | None:
    """A TF-layout tensor of rank <= 4 broadcast-aligned with an NCHW view of an NHWC tensor (None if rank > 4)."""
    r = t.dim()
    if r == 0:
        return t
    if r > 4:
        return None
    if r < 4:
        t = t.reshape((1,) * (4 - r) + tuple(t.shape))
    return t.permute(0, 3, 1, 2)


def _binary(fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]) -> OpFn:
    def op(args: list[Value]) -> list[Value]:
        (a, an), (b, bn) = args[0], args[1]
        if an == bn:
            return [(fn(a, b), an)]
        if an:
            lb = _lift(b)
            return [(fn(a, lb), True)] if lb is not None else [(fn(_tf(args[0]), b), False)]
        la = _lift(a)
        return [(fn(la, b), True)] if la is not None else [(fn(a, _tf(args[1])), False)]
    return op


def _unary(fn: Callable[[torch.Tensor], torch.Tensor]) -> OpFn:
    def op(args: list[Value]) -> list[Value]:
        t, nchw = args[0]
        return [(fn(t), nchw)]
    return op


def _floor_div(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    if a.is_floating_point():
        return torch.floor(a / b)
    return torch.div(a, b, rounding_mode="floor")


def _floor_mod(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    if not a.is_floating_point():
        return torch.remainder(a, b)  # sign of the divisor, like TF's FloorMod
    r = torch.fmod(a, b)  # TF: trunc_mod, moved into the divisor's sign when they differ
    return torch.where((r != 0) & ((b < 0) != (r < 0)), r + b, r)


# ---------------------------------------------------------------- padding, resize, slicing, top-k

def same_pads(size: int, k: int, stride: int, dilation: int = 1) -> tuple[int, int]:
    """TF SAME padding (before, after) along one axis: the odd pixel goes after (bottom/right)."""
    eff = (k - 1) * dilation + 1
    out = -(-size // stride)
    total = max((out - 1) * stride + eff - size, 0)
    return total // 2, total - total // 2


def _is_cl(x: torch.Tensor) -> bool:
    return x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()


def _resize_src(in_size: int, out_size: int, align_corners: bool, half_pixel: bool) -> np.ndarray:
    """Source coordinate per output pixel in float64, as TF.js's CPU kernel computes it."""
    eff_in = in_size - 1 if align_corners and out_size > 1 else in_size
    eff_out = out_size - 1 if align_corners and out_size > 1 else out_size
    ratio = eff_in / eff_out
    dst = np.arange(out_size, dtype=np.float64)
    return ratio * (dst + 0.5) - 0.5 if half_pixel else ratio * dst


def _resize_plan(in_size: int, out_size: int, align_corners: bool, half_pixel: bool
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, bool]:
    """(lower index, upper index, fraction) per output pixel, and whether torch's interpolate gives the same.

    torch's bilinear kernel computes source coordinates in float32; where those equal TF.js's float64
    ones (power-of-two ratios like the graph's 2x upsamplings, most camera sizes), `F.interpolate`
    (fast, keeps channels_last) is used: align_corners maps to torch's align_corners=True,
    half_pixel_centers to align_corners=False, and the legacy mode to align_corners=True on an input
    padded by one replicated row/column (scale in/out instead of (in-1)/(out-1)).
    """
    src = _resize_src(in_size, out_size, align_corners, half_pixel)
    lo = np.maximum(0.0, np.floor(src))
    frac = src - lo
    hi = np.minimum(in_size - 1, np.ceil(src))
    lo = np.minimum(lo, in_size - 1)
    dst = np.arange(out_size, dtype=np.float32)
    f32 = np.float32
    if half_pixel:
        torch_src = np.maximum(f32(in_size) / f32(out_size) * (dst + f32(0.5)) - f32(0.5), f32(0))
        same = np.array_equal(torch_src.astype(np.float64), np.maximum(src, 0.0))
    else:
        t_in, t_out = (in_size, out_size) if align_corners else (in_size + 1, out_size + 1)
        scale = f32(t_in - 1) / f32(t_out - 1) if t_out > 1 else f32(0)
        same = np.array_equal((scale * dst).astype(np.float64), src)
    return (torch.from_numpy(lo.astype(np.int64)), torch.from_numpy(hi.astype(np.int64)),
            torch.from_numpy(frac.astype(np.float32)), bool(same))


_RESIZE_CACHE: dict[tuple[int, int, bool, bool], tuple[torch.Tensor, torch.Tensor, torch.Tensor, bool]] = {}


def resize_bilinear(x: torch.Tensor, size: tuple[int, int], align_corners: bool = False,
                    half_pixel_centers: bool = False, fast: bool = True) -> torch.Tensor:
    """TF/TF.js ResizeBilinear of an NCHW float tensor (TF's default is the legacy `src = dst * in/out` mode).

    `fast=False` always takes the gather path (the TF.js kernel's arithmetic, float32 lerps).
    """
    if align_corners and half_pixel_centers:
        raise ValueError("ResizeBilinear: align_corners and half_pixel_centers cannot both be set")
    h, w = int(x.shape[2]), int(x.shape[3])
    oh, ow = int(size[0]), int(size[1])
    if not x.is_floating_point():
        x = x.float()
    if (h, w) == (oh, ow):  # every mode maps each pixel onto itself
        return x
    plans = []
    for n, o in ((h, oh), (w, ow)):
        key = (n, o, align_corners, half_pixel_centers)
        if key not in _RESIZE_CACHE:
            _RESIZE_CACHE[key] = _resize_plan(n, o, align_corners, half_pixel_centers)
        plans.append(_RESIZE_CACHE[key])
    (y0, y1, fy, fast_y), (x0, x1, fx, fast_x) = plans
    if fast and fast_y and fast_x:
        if half_pixel_centers:
            return F.interpolate(x, size=(oh, ow), mode="bilinear", align_corners=False)
        if align_corners:
            return F.interpolate(x, size=(oh, ow), mode="bilinear", align_corners=True)
        padded = F.pad(x, (0, 1, 0, 1), mode="replicate")
        y = F.interpolate(padded, size=(oh + 1, ow + 1), mode="bilinear", align_corners=True)[:, :, :oh, :ow]
        return y.contiguous(memory_format=torch.channels_last if _is_cl(x) else torch.contiguous_format)
    left, right = x.index_select(3, x0), x.index_select(3, x1)
    cols = left + (right - left) * fx.to(x.dtype)  # the top and bottom rows' column lerp, as TF.js does
    top, bottom = cols.index_select(2, y0), cols.index_select(2, y1)
    return top + (bottom - top) * fy.to(x.dtype).view(-1, 1)


def strided_slice(x: torch.Tensor, begin: Sequence[int], end: Sequence[int], strides: Sequence[int],
                  begin_mask: int = 0, end_mask: int = 0, ellipsis_mask: int = 0, new_axis_mask: int = 0,
                  shrink_axis_mask: int = 0) -> torch.Tensor:
    """TF StridedSlice on a TF-layout tensor (all masks; negative strides by flipping)."""
    n = len(begin)
    if not (len(end) == n and len(strides) == n):
        raise ValueError("StridedSlice: begin, end and strides differ in length")
    rank = x.dim()
    real = sum(1 for i in range(n) if not (new_axis_mask >> i) & 1 and not (ellipsis_mask >> i) & 1)
    index: list = []
    dim = 0
    seen_ellipsis = False
    for i in range(n):
        if (ellipsis_mask >> i) & 1 and not seen_ellipsis:
            seen_ellipsis = True
            k = rank - real
            index.extend([slice(None)] * k)
            dim += k
            continue
        if (new_axis_mask >> i) & 1:
            index.append(None)
            continue
        if dim >= rank:
            raise ValueError(f"StridedSlice: index {i} beyond rank {rank}")
        size = int(x.shape[dim])
        if (shrink_axis_mask >> i) & 1:
            b = begin[i] + size if begin[i] < 0 else begin[i]
            if not 0 <= b < size:
                raise ValueError(f"StridedSlice: shrink index {begin[i]} out of range for size {size}")
            index.append(b)
        else:
            s = strides[i]
            if s == 0:
                raise ValueError("StridedSlice: stride 0")
            sl = slice(None if (begin_mask >> i) & 1 else begin[i], None if (end_mask >> i) & 1 else end[i], s)
            if s < 0:  # flip this axis, then take the mirrored slice with a positive step
                a, b, st = sl.indices(size)
                x = x.flip(dim)
                count = len(range(a, b, st))
                start = size - 1 - a
                sl = slice(start, start + count * (-st), -st) if count else slice(0, 0)
            index.append(sl)
        dim += 1
    return x[tuple(index)]


def _top_k_row(row: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor] | None:
    """Exact top-k of a long 1-D row via a threshold: the k-th largest of a strided sample bounds it below.

    Every element >= that threshold is a candidate (at least k of them: the sample's top k); a stable
    sort of the candidates, kept in index order, gives TF.js's order. None if the candidates are too many.
    """
    n = row.numel()
    step = max(1, n // (k * 64))
    t = torch.topk(row[::step], k, sorted=False).values.min()
    cand = torch.nonzero(row >= t).squeeze(1)
    if cand.numel() > 64 * k * 8:
        return None
    vals = row[cand]
    order = torch.sort(vals, descending=True, stable=True).indices[:k]
    return vals[order], cand[order]


def top_k(x: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Top-k along the last axis, sorted, ties broken by the lower index (TF.js's CPU kernel)."""
    n = x.shape[-1]
    if k > n:
        raise ValueError(f"TopKV2: k={k} is larger than the last dimension {n}")
    if k > 0 and n >= 64 * k * 16 and x.is_floating_point():
        rows = x.reshape(-1, n)
        got = [_top_k_row(r, k) for r in rows]
        if all(g is not None for g in got):
            vals = torch.stack([g[0] for g in got]).reshape(*x.shape[:-1], k)
            idx = torch.stack([g[1] for g in got]).reshape(*x.shape[:-1], k)
            return vals, idx.to(torch.int32)
    vals, idx = torch.topk(x, k, dim=-1, largest=True, sorted=True)
    if k == 0:
        return vals, idx.to(torch.int32)
    kth = vals[..., -1:]
    unique = bool((vals[..., 1:] != vals[..., :-1]).all()) and bool(((x == kth).sum(-1) == 1).all())
    if not unique:  # ties: a stable descending sort keeps equal values in index order
        vals, idx = torch.sort(x, dim=-1, descending=True, stable=True)
        vals, idx = vals[..., :k], idx[..., :k]
    return vals, idx.to(torch.int32)


# ---------------------------------------------------------------- weights

_VALUE_BYTES = {"float32": 4, "int32": 4, "bool": 1, "uint8": 1, "uint16": 2, "float16": 2}


def decode_weights(manifest: list, data: bytes, source: str) -> dict[str, np.ndarray]:
    """Weights of a TF.js manifest from the concatenated shard bytes (float16 / uint8 / uint16 dequantised)."""
    out: dict[str, np.ndarray] = {}
    offset = 0
    try:
        specs = [w for group in manifest for w in group["weights"]]
    except (TypeError, KeyError) as exc:
        raise UserError(f"{source}: weightsManifest is malformed ({exc!r})") from None
    for spec in specs:
        try:
            name, dtype, shape = spec["name"], spec["dtype"], [int(d) for d in spec["shape"]]
        except (TypeError, KeyError, ValueError) as exc:
            raise UserError(f"{source}: malformed weight entry {spec!r} ({exc!r})") from None
        quant = spec.get("quantization")
        count = math.prod(shape)
        qdtype = quant["dtype"] if quant else dtype
        if qdtype not in _VALUE_BYTES or dtype not in ("float32", "int32", "bool"):
            raise UserError(f"{source}: weight {name}: unsupported dtype {dtype} (stored as {qdtype})")
        nbytes = count * _VALUE_BYTES[qdtype]
        if offset + nbytes > len(data):
            raise UserError(f"{source}: weight data too short: {name} needs bytes {offset}..{offset + nbytes} "
                            f"but the shards hold {len(data)}")
        raw = np.frombuffer(data, dtype="<" + {"float32": "f4", "int32": "i4", "bool": "u1", "uint8": "u1",
                                                "uint16": "u2", "float16": "f2"}[qdtype], count=count, offset=offset)
        offset += nbytes
        if quant and qdtype == "float16":
            if dtype != "float32":
                raise UserError(f"{source}: weight {name}: float16 quantisation of {dtype}")
            arr = raw.astype(np.float32)
        elif quant:
            deq = raw.astype(np.float64) * float(quant["scale"]) + float(quant["min"])
            arr = deq.astype(np.float32) if dtype == "float32" else np.round(deq).astype(np.int32)
        else:
            arr = raw.astype(bool) if dtype == "bool" else raw.copy()
        out[name] = arr.reshape(shape)
    if offset != len(data):
        raise UserError(f"{source}: weight shards hold {len(data)} bytes but the manifest describes {offset}")
    return out


def read_model_files(model_json: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """The parsed model.json and its decoded weights (shard paths relative to the json); UserError names the file."""
    model_json = Path(model_json)
    source = model_json.name
    try:
        spec = json.loads(model_json.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{source}: cannot read the model json: {exc}") from None
    if not isinstance(spec, dict):
        raise UserError(f"{source}: not a TF.js graph model (top level is not an object)")
    manifest = spec.get("weightsManifest", [])
    chunks = []
    try:
        paths = [p for group in manifest for p in group["paths"]]
    except (TypeError, KeyError) as exc:
        raise UserError(f"{source}: weightsManifest is malformed ({exc!r})") from None
    for p in paths:
        shard = model_json.parent / p
        try:
            chunks.append(shard.read_bytes())
        except OSError as exc:
            raise UserError(f"{source}: cannot read weight shard {shard.name}: {exc.strerror or exc}") from None
    weights = decode_weights(manifest, b"".join(chunks), f"{source} ({', '.join(paths) or 'no shards'})")
    return spec, weights


# ---------------------------------------------------------------- the model

class GraphModel:
    """A TF.js graph model compiled to torch closures; `run` feeds inputs and fetches named outputs."""

    def __init__(self, spec: dict, weights: Mapping[str, np.ndarray], source: str = "model.json"):
        self.source = source
        try:
            raw_nodes = spec["modelTopology"]["node"]
            if not isinstance(raw_nodes, list):
                raise TypeError("modelTopology.node is not a list")
        except (TypeError, KeyError) as exc:
            raise UserError(f"{source}: not a TF.js graph model: no modelTopology.node ({exc!r})") from None
        fmt = spec.get("format")
        if fmt not in (None, "graph-model"):
            raise UserError(f"{source}: format is {fmt!r}, expected 'graph-model'")
        self.nodes: dict[str, _Node] = {}
        for i, n in enumerate(raw_nodes):
            try:
                name, op = str(n["name"]), str(n["op"])
                inputs = [_parse_input(s) for s in n.get("input", []) if not s.startswith("^")]
                attr = dict(n.get("attr", {}))
            except (TypeError, KeyError, AttributeError, ValueError) as exc:
                raise UserError(f"{source}: modelTopology.node[{i}] is malformed ({exc!r})") from None
            if name in self.nodes:
                raise UserError(f"{source}: duplicate node name {name}")
            self.nodes[name] = _Node(name, op, inputs, attr)
        for node in self.nodes.values():
            for src, _ in node.inputs:
                if src not in self.nodes:
                    raise UserError(f"{source}: node {node.name} reads {src}, which names no node")
        self.consts: dict[str, torch.Tensor] = {}
        for node in self.nodes.values():
            if node.op == "Const":
                if node.name not in weights:
                    raise UserError(f"{source}: constant {node.name} has no entry in the weights manifest")
                self.consts[node.name] = torch.from_numpy(np.array(weights[node.name], order="C"))
        self.inputs = [n.name for n in self.nodes.values() if n.op == "Placeholder"]
        read = {src for n in self.nodes.values() for src, _ in n.inputs}
        self.outputs = [n.name for n in self.nodes.values() if n.op != "Const" and n.name not in read]
        self._fns: dict[str, OpFn] = {}
        for node in self.nodes.values():
            if node.op in ("Const", "Placeholder"):
                continue
            builder = _BUILDERS.get(node.op)
            if builder is None:
                raise UserError(f"{source}: unsupported op {node.op} in node {node.name}")
            try:
                self._fns[node.name] = builder(node, self)
            except (_CompileError, ValueError, TypeError, KeyError) as exc:  # bad attrs: base64, ints, lists
                raise UserError(f"{source}: node {node.name} ({node.op}): {exc}") from None
        self._plans: dict[tuple[tuple[str, ...], tuple[str, ...]], _Plan] = {}

    # -- construction

    @classmethod
    def load(cls, model_json: Path) -> GraphModel:
        """Parse model.json and its weight shards (paths relative to the json); UserError names a bad file."""
        spec, weights = read_model_files(model_json)
        return cls(spec, weights, Path(model_json).name)

    @classmethod
    def from_spec(cls, spec: dict, data: bytes = b"", source: str = "model.json") -> GraphModel:
        """A model from an in-memory model.json dict and its concatenated weight bytes (tests, tools)."""
        return cls(spec, decode_weights(spec.get("weightsManifest", []), data, source), source)

    # -- compile helpers used by the op builders

    def input_shape(self, name: str) -> tuple[int, ...] | None:
        """The declared shape of a Placeholder (-1 for free dimensions), None if unknown."""
        node = self.nodes.get(name)
        if node is None or node.op != "Placeholder":
            raise UserError(f"{self.source}: no graph input {name}")
        return _placeholder_shape(node)

    def const_value(self, ref: tuple[str, int]) -> np.ndarray | None:
        """The value of a constant input at compile time, or None if it is computed."""
        name, idx = ref
        t = self.consts.get(name)
        return t.numpy() if t is not None and idx == 0 else None

    # -- execution

    def _plan(self, outputs: tuple[str, ...], feeds: tuple[str, ...]) -> _Plan:
        key = (outputs, feeds)
        if key in self._plans:
            return self._plans[key]
        fed = {}
        for f in feeds:
            name, idx = _parse_input(f)
            if name not in self.nodes or idx != 0:
                raise UserError(f"{self.source}: no graph input {f}")
            fed[name] = f
        wanted = []
        for o in outputs:
            name, idx = _parse_input(o)
            if name not in self.nodes:
                raise UserError(f"{self.source}: no node {name} to fetch")
            wanted.append((o, name, idx))
        order: list[str] = []
        state: dict[str, int] = {}  # 1 visiting, 2 done
        for _, root, _ in wanted:
            stack = [(root, False)]
            while stack:
                name, expanded = stack.pop()
                if expanded:
                    state[name] = 2
                    order.append(name)
                    continue
                if state.get(name) == 2:
                    continue
                if state.get(name) == 1:
                    raise UserError(f"{self.source}: the graph has a cycle through {name}")
                state[name] = 1
                stack.append((name, True))
                node = self.nodes[name]
                if name in fed or node.op in ("Const", "Placeholder"):
                    continue
                for src, _ in reversed(node.inputs):
                    if state.get(src) != 2:
                        if state.get(src) == 1:
                            raise UserError(f"{self.source}: the graph has a cycle through {src}")
                        stack.append((src, False))
        slot = {name: i for i, name in enumerate(order)}
        consts, feed_list, steps = [], [], []
        last_use: dict[str, int] = {}
        for name in order:
            node = self.nodes[name]
            if name in fed:
                shape = _placeholder_shape(node) if node.op == "Placeholder" else None
                dtype = _torch_dtype(_a_type(node.attr, "dtype")) if node.op == "Placeholder" else None
                feed_list.append((fed[name], slot[name], dtype, shape))
            elif node.op == "Const":
                consts.append((slot[name], [(self.consts[name], False)]))
            elif node.op == "Placeholder":
                raise UserError(f"{self.source}: input {name} is needed for {', '.join(outputs)} but not given")
            else:
                for src, _ in node.inputs:
                    last_use[src] = len(steps)
                steps.append([self._fns[name], [(slot[s], i) for s, i in node.inputs], slot[name], ()])
        keep = {name for _, name, _ in wanted}
        frees: dict[int, list[int]] = {}
        for src, step in last_use.items():
            if src not in keep and self.nodes[src].op != "Const":
                frees.setdefault(step, []).append(slot[src])
        for i, step in enumerate(steps):
            step[3] = tuple(frees.get(i, ()))
        plan = _Plan(consts=consts, feeds=feed_list, steps=[tuple(s) for s in steps],
                     names=[n for n in order if n not in fed and self.nodes[n].op not in ("Const", "Placeholder")],
                     outputs=[(o, slot[n], i) for o, n, i in wanted])
        self._plans[key] = plan
        return plan

    def run(self, inputs: Mapping[str, np.ndarray | torch.Tensor], outputs: Sequence[str]) -> dict[str, np.ndarray]:
        """Feed `inputs` (TF layouts) and return the named `outputs` ('name' or 'name:1') as numpy arrays."""
        plan = self._plan(tuple(outputs), tuple(sorted(inputs)))
        env: list = [None] * (len(plan.consts) + len(plan.feeds) + len(plan.steps))
        with torch.inference_mode():
            for s, vals in plan.consts:
                env[s] = vals
            for key, s, dtype, shape in plan.feeds:
                env[s] = [self._feed(key, inputs[key], dtype, shape)]
            step = 0
            try:
                for step, (fn, refs, s, frees) in enumerate(plan.steps):  # noqa: B007 (step names a failure)
                    env[s] = fn([env[a][b] for a, b in refs])
                    for f in frees:
                        env[f] = None
            except (RuntimeError, ValueError, IndexError) as exc:
                node = self.nodes[plan.names[step]]
                raise UserError(f"{self.source}: node {node.name} ({node.op}) failed: {exc}") from exc
            return {name: _tf(env[s][idx]).contiguous().numpy().copy() for name, s, idx in plan.outputs}

    def _feed(self, key: str, value: np.ndarray | torch.Tensor, dtype: torch.dtype | None,
              shape: tuple[int, ...] | None) -> Value:
        t = value if isinstance(value, torch.Tensor) else torch.from_numpy(np.array(value, order="C"))
        if dtype is not None and t.dtype != dtype:
            t = t.to(dtype)
        if shape is not None and (len(shape) != t.dim()
                                  or any(d >= 0 and d != s for d, s in zip(shape, t.shape, strict=True))):
            raise UserError(f"{self.source}: input {key} has shape {tuple(t.shape)}, the graph expects {shape}")
        if t.dim() == 4 and t.is_floating_point():
            return t.permute(0, 3, 1, 2), True
        return t, False


def _parse_input(s: str) -> tuple[str, int]:
    name, sep, idx = s.rpartition(":")
    if sep and idx.isdigit():
        return name, int(idx)
    return s, 0


def _placeholder_shape(node: _Node) -> tuple[int, ...] | None:
    shape = node.attr.get("shape", {}).get("shape")
    if not shape or shape.get("unknownRank"):
        return None
    return tuple(int(d.get("size", -1)) for d in shape.get("dim", []))


# ---------------------------------------------------------------- op builders

def _need_const(model: GraphModel, node: _Node, i: int, what: str) -> np.ndarray:
    if i >= len(node.inputs):
        raise _CompileError(f"missing input {i} ({what})")
    v = model.const_value(node.inputs[i])
    if v is None:
        raise _CompileError(f"{what} must be a constant")
    return v


def _scalar(v: np.ndarray | torch.Tensor) -> int:
    """The single value of a scalar or one-element shape/axis/k input."""
    flat = v.reshape(-1)
    if flat.shape[0] != 1:
        raise ValueError(f"expected one value, got {flat.shape[0]}")
    return int(flat[0])


def _check_inputs(node: _Node, n: int) -> None:
    if len(node.inputs) < n:
        raise _CompileError(f"expects {n} inputs, has {len(node.inputs)}")


def _activation(node: _Node, name: str | None, alpha: torch.Tensor | None) -> Callable[[torch.Tensor], torch.Tensor]:
    if name is None:
        return lambda y: y
    if name == "Relu":
        return torch.relu_
    if name == "Relu6":
        return lambda y: y.clamp_(0.0, 6.0)
    if name == "Sigmoid":
        return torch.sigmoid_
    if name == "Tanh":
        return torch.tanh_
    if name == "Elu":
        return lambda y: F.elu(y, inplace=True)
    if name == "LeakyRelu":
        slope = _a_float(node.attr, "leakyrelu_alpha", 0.2)
        return lambda y: F.leaky_relu(y, slope, inplace=True)
    if name == "Prelu" and alpha is not None:
        a = _lift(alpha)
        return lambda y: torch.where(y < 0, y * a, y)
    raise _CompileError(f"unsupported fused activation {name}")


def _conv_builder(depthwise: bool, fused: bool) -> Callable[[_Node, GraphModel], OpFn]:
    def build(node: _Node, model: GraphModel) -> OpFn:
        _check_inputs(node, 2)
        attr = node.attr
        fmt = _a_str(attr, "data_format", "NHWC")
        if fmt != "NHWC":
            raise _CompileError(f"data_format {fmt}")
        strides = _a_ints(attr, "strides", (1, 1, 1, 1))
        dil = _a_ints(attr, "dilations", (1, 1, 1, 1))
        if len(strides) != 4 or strides[0] != 1 or strides[3] != 1 or len(dil) != 4 or dil[0] != 1 or dil[3] != 1:
            raise _CompileError(f"strides {strides} / dilations {dil}")
        stride, dilation = (strides[1], strides[2]), (dil[1], dil[2])
        padding = _a_str(attr, "padding", "VALID")
        explicit = _a_ints(attr, "explicit_paddings")
        if padding not in ("SAME", "VALID", "EXPLICIT") or (padding == "EXPLICIT" and len(explicit) != 8):
            raise _CompileError(f"padding {padding} {explicit}")
        fused_ops = _a_strs(attr, "fused_ops") if fused else []
        num_args = _a_int(attr, "num_args", 0) if fused else 0
        bias_np, alpha_np, act = None, None, None
        if fused_ops:
            if fused_ops[0] != "BiasAdd" or len(fused_ops) > 2:
                raise _CompileError(f"fused_ops {fused_ops}")
            act = fused_ops[1] if len(fused_ops) == 2 else None
            expect = 2 if act == "Prelu" else 1
            if num_args != expect:
                raise _CompileError(f"num_args {num_args} for fused_ops {fused_ops}")
            bias_np = _need_const(model, node, 2, "bias")
            if act == "Prelu":
                alpha_np = _need_const(model, node, 3, "prelu alpha")
        elif num_args:
            raise _CompileError(f"num_args {num_args} without fused_ops")
        f = _need_const(model, node, 1, "filter").astype(np.float32)
        if f.ndim != 4:
            raise _CompileError(f"filter of shape {f.shape}")
        kh, kw, cin, m = f.shape
        if depthwise:  # [kh, kw, C, M] -> [C*M, 1, kh, kw]; TF's output channel c*M + m is torch's group c, member m
            weight = torch.from_numpy(np.ascontiguousarray(f.transpose(2, 3, 0, 1).reshape(cin * m, 1, kh, kw)))
        else:  # HWIO -> OIHW
            weight = torch.from_numpy(np.ascontiguousarray(f.transpose(3, 2, 0, 1)))
        bias = torch.from_numpy(np.ascontiguousarray(bias_np.astype(np.float32))) if bias_np is not None else None
        if bias is not None and bias.numel() != weight.shape[0]:
            raise _CompileError(f"bias of {bias.numel()} values for {weight.shape[0]} channels")
        alpha = torch.from_numpy(alpha_np.astype(np.float32)) if alpha_np is not None else None
        activate = _activation(node, act, alpha)
        pads_cache: dict[tuple[int, int], tuple[int, int, int, int]] = {}

        def pads(h: int, w: int) -> tuple[int, int, int, int]:
            if (h, w) not in pads_cache:
                if padding == "SAME":
                    pads_cache[(h, w)] = same_pads(h, kh, stride[0], dilation[0]) + same_pads(w, kw, stride[1],
                                                                                             dilation[1])
                elif padding == "EXPLICIT":
                    pads_cache[(h, w)] = (explicit[2], explicit[3], explicit[4], explicit[5])
                else:
                    pads_cache[(h, w)] = (0, 0, 0, 0)
            return pads_cache[(h, w)]

        def op(args: list[Value]) -> list[Value]:
            x = _as_nchw(args[0])
            c = x.shape[1]
            groups = c if depthwise else c // cin
            t, b, left, r = pads(x.shape[2], x.shape[3])
            if t == b and left == r:
                y = F.conv2d(x, weight, bias, stride, (t, left), dilation, groups)
            else:
                y = F.conv2d(F.pad(x, (left, r, t, b)), weight, bias, stride, 0, dilation, groups)
            return [(activate(y), True)]
        return op
    return build


def _build_pool(node: _Node, model: GraphModel) -> OpFn:
    attr = node.attr
    fmt = _a_str(attr, "data_format", "NHWC")
    ksize, strides = _a_ints(attr, "ksize"), _a_ints(attr, "strides")
    padding = _a_str(attr, "padding", "VALID")
    if fmt != "NHWC" or len(ksize) != 4 or len(strides) != 4 or ksize[0] != 1 or ksize[3] != 1 or strides[0] != 1 \
            or strides[3] != 1 or padding not in ("SAME", "VALID"):
        raise _CompileError(f"ksize {ksize} strides {strides} padding {padding} data_format {fmt}")
    k, s = (ksize[1], ksize[2]), (strides[1], strides[2])

    def op(args: list[Value]) -> list[Value]:
        x = _as_nchw(args[0])
        if padding == "SAME":
            t, b = same_pads(x.shape[2], k[0], s[0])
            left, r = same_pads(x.shape[3], k[1], s[1])
        else:
            t = b = left = r = 0
        if t == b and left == r and t <= k[0] // 2 and left <= k[1] // 2:
            y = F.max_pool2d(x, k, s, (t, left))  # implicit -inf padding, like TF
        else:
            y = F.max_pool2d(F.pad(x, (left, r, t, b), value=-math.inf), k, s)
        return [(y, True)]
    return op


def _build_reduce(kind: str) -> Callable[[_Node, GraphModel], OpFn]:
    def build(node: _Node, model: GraphModel) -> OpFn:
        _check_inputs(node, 2)
        axes_c = model.const_value(node.inputs[1])
        keep = _a_bool(node.attr, "keep_dims")

        def reduce(t: torch.Tensor, axes: tuple[int, ...]) -> torch.Tensor:
            if not axes:
                return t
            if kind == "Mean":
                return t.mean(axes, keepdim=keep)
            if kind == "Sum":
                return t.sum(axes, keepdim=keep)
            if kind == "Max":
                return t.amax(axes, keepdim=keep)
            return t.amin(axes, keepdim=keep)

        def op(args: list[Value]) -> list[Value]:
            raw = axes_c if axes_c is not None else args[1][0].numpy()
            t, nchw = args[0]
            rank = t.dim()
            axes = tuple(sorted({int(a) % rank for a in np.atleast_1d(raw)}))
            if nchw and keep:
                return [(reduce(t, tuple(_NHWC_TO_NCHW_AXIS[a] for a in axes)), True)]
            return [(reduce(_tf(args[0]), axes), False)]
        return op
    return build


def _build_concat(node: _Node, model: GraphModel) -> OpFn:
    n = _a_int(node.attr, "N", len(node.inputs) - 1)
    _check_inputs(node, n + 1)
    axis_c = model.const_value(node.inputs[n])

    def op(args: list[Value]) -> list[Value]:
        axis = _scalar(axis_c if axis_c is not None else args[n][0])
        parts = args[:n]
        rank = parts[0][0].dim()
        axis %= rank
        if rank == 4 and any(nchw for _, nchw in parts):
            return [(torch.cat([_as_nchw(p) for p in parts], _NHWC_TO_NCHW_AXIS[axis]), True)]
        return [(torch.cat([p[0] for p in parts], axis), False)]
    return op


def _build_reshape(node: _Node, model: GraphModel) -> OpFn:
    _check_inputs(node, 2)
    shape_c = model.const_value(node.inputs[1])
    shape = tuple(int(d) for d in shape_c.reshape(-1)) if shape_c is not None else None

    def op(args: list[Value]) -> list[Value]:
        s = shape if shape is not None else tuple(int(d) for d in args[1][0].reshape(-1).tolist())
        return [(_tf(args[0]).reshape(s), False)]
    return op


def _build_expand_dims(node: _Node, model: GraphModel) -> OpFn:
    _check_inputs(node, 2)
    dim_c = model.const_value(node.inputs[1])

    def op(args: list[Value]) -> list[Value]:
        t = _tf(args[0])
        d = _scalar(dim_c if dim_c is not None else args[1][0])
        return [(t.unsqueeze(d if d >= 0 else d + t.dim() + 1), False)]
    return op


def _build_squeeze(node: _Node, model: GraphModel) -> OpFn:
    dims = _a_ints(node.attr, "squeeze_dims") or _a_ints(node.attr, "axis")

    def op(args: list[Value]) -> list[Value]:
        t = _tf(args[0])
        if not dims:
            return [(t.squeeze(), False)]
        keep = [s for i, s in enumerate(t.shape) if i not in {d % t.dim() for d in dims}]
        return [(t.reshape(keep), False)]
    return op


def _build_cast(node: _Node, model: GraphModel) -> OpFn:
    dst = _torch_dtype(_a_type(node.attr, "DstT"))
    return _unary(lambda t: t.to(dst))


def _build_strided_slice(node: _Node, model: GraphModel) -> OpFn:
    _check_inputs(node, 4)
    masks = {k: _a_int(node.attr, k) for k in ("begin_mask", "end_mask", "ellipsis_mask", "new_axis_mask",
                                               "shrink_axis_mask")}
    consts = [model.const_value(node.inputs[i]) for i in (1, 2, 3)]

    def op(args: list[Value]) -> list[Value]:
        b, e, s = (c.reshape(-1).tolist() if c is not None else args[i][0].reshape(-1).tolist()
                   for i, c in zip((1, 2, 3), consts, strict=True))
        return [(strided_slice(_tf(args[0]), b, e, s, **masks), False)]
    return op


def _build_topk(node: _Node, model: GraphModel) -> OpFn:
    _check_inputs(node, 2)
    k_c = model.const_value(node.inputs[1])

    def op(args: list[Value]) -> list[Value]:
        k = _scalar(k_c if k_c is not None else args[1][0])
        vals, idx = top_k(_tf(args[0]), k)
        return [(vals, False), (idx, False)]
    return op


def _build_gather(node: _Node, model: GraphModel) -> OpFn:
    _check_inputs(node, 3 if node.op == "GatherV2" else 2)
    if _a_int(node.attr, "batch_dims") != 0:
        raise _CompileError(f"batch_dims {_a_int(node.attr, 'batch_dims')}")
    axis_c = model.const_value(node.inputs[2]) if node.op == "GatherV2" else np.array(0)

    def op(args: list[Value]) -> list[Value]:
        params, idx = _tf(args[0]), _tf(args[1])
        axis = _scalar(axis_c if axis_c is not None else args[2][0]) % params.dim()
        flat = params.index_select(axis, idx.reshape(-1).long())
        shape = tuple(params.shape[:axis]) + tuple(idx.shape) + tuple(params.shape[axis + 1:])
        return [(flat.reshape(shape), False)]
    return op


def _build_resize(node: _Node, model: GraphModel) -> OpFn:
    _check_inputs(node, 2)
    align, half = _a_bool(node.attr, "align_corners"), _a_bool(node.attr, "half_pixel_centers")
    if align and half:
        raise _CompileError("align_corners and half_pixel_centers both set")
    size_c = model.const_value(node.inputs[1])

    def op(args: list[Value]) -> list[Value]:
        size = (size_c if size_c is not None else args[1][0].numpy()).reshape(-1).tolist()
        return [(resize_bilinear(_as_nchw(args[0]), (int(size[0]), int(size[1])), align, half), True)]
    return op


def _build_identity(node: _Node, model: GraphModel) -> OpFn:
    return lambda args: [args[0]]


def _build_bias_add(node: _Node, model: GraphModel) -> OpFn:
    if _a_str(node.attr, "data_format", "NHWC") != "NHWC":
        raise _CompileError("data_format NCHW")
    return _binary(torch.add)


def _simple(fn: OpFn) -> Callable[[_Node, GraphModel], OpFn]:
    return lambda node, model: fn


_BUILDERS: dict[str, Callable[[_Node, GraphModel], OpFn]] = {
    "_FusedConv2D": _conv_builder(depthwise=False, fused=True),
    "Conv2D": _conv_builder(depthwise=False, fused=False),
    "FusedDepthwiseConv2dNative": _conv_builder(depthwise=True, fused=True),
    "DepthwiseConv2dNative": _conv_builder(depthwise=True, fused=False),
    "MaxPool": _build_pool,
    "Mean": _build_reduce("Mean"),
    "Sum": _build_reduce("Sum"),
    "Max": _build_reduce("Max"),
    "Min": _build_reduce("Min"),
    "ConcatV2": _build_concat,
    "Reshape": _build_reshape,
    "ExpandDims": _build_expand_dims,
    "Squeeze": _build_squeeze,
    "Cast": _build_cast,
    "StridedSlice": _build_strided_slice,
    "TopKV2": _build_topk,
    "GatherV2": _build_gather,
    "ResizeBilinear": _build_resize,
    "BiasAdd": _build_bias_add,
    "Add": _simple(_binary(torch.add)),
    "AddV2": _simple(_binary(torch.add)),
    "Sub": _simple(_binary(torch.sub)),
    "Mul": _simple(_binary(torch.mul)),
    "RealDiv": _simple(_binary(torch.div)),
    "Maximum": _simple(_binary(torch.maximum)),
    "Minimum": _simple(_binary(torch.minimum)),
    "FloorDiv": _simple(_binary(_floor_div)),
    "FloorMod": _simple(_binary(_floor_mod)),
    "Equal": _simple(_binary(torch.eq)),
    "NotEqual": _simple(_binary(torch.ne)),
    "Greater": _simple(_binary(torch.gt)),
    "GreaterEqual": _simple(_binary(torch.ge)),
    "Less": _simple(_binary(torch.lt)),
    "LessEqual": _simple(_binary(torch.le)),
    "Relu": _simple(_unary(torch.relu)),
    "Relu6": _simple(_unary(lambda t: t.clamp(0.0, 6.0))),
    "Sigmoid": _simple(_unary(torch.sigmoid)),
    "Tanh": _simple(_unary(torch.tanh)),
    "Neg": _simple(_unary(torch.neg)),
    **{op: _build_identity for op in _PASS_THROUGH},
}
