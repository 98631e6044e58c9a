"""Faster variants of the TF.js runner: oneDNN convs with their epilogues fused at compile time.

`optimize` rewrites a compiled GraphModel in place of its reference closures:

- every conv calls oneDNN directly (`mkldnn::_convolution_pointwise`): torch's `F.conv2d` sends a
  1x1 conv of batch 1 on one thread to its slow im2col path, which also copies channels_last
  inputs to NCHW and back (measured: a third of the reference runner's time);
- CenterNet's peak mask `x * Cast(Equal(x, MaxPool(x)))` is one `where` after the pool, and
  sigmoids floor their logits so that no denormal floats reach it (see `_sigmoid_op`), and
  TopKV2 skips the reference's full sort when there are ties (`kernels.top_k_fast`);
- a conv's epilogue runs inside the conv: TF's fused Relu/Relu6/Sigmoid/Tanh, a following Relu or
  Relu6 node, the hard-swish pattern `(c*x) * relu6(x + 3)` and a residual `Add`;
- the hard-swish pattern `(c*x) * relu6(x + 3)` (c = 1/6 stored as float16, 0.16663) runs in three
  passes instead of four, in TF's order (float32); in bfloat16 it becomes the conv's `hardswish`
  post-op times 6c, that scale folded into the weights of the convs reading it when only convs do;
- `bf16`: weights and activations in bfloat16 (oneDNN uses AMX where the CPU has it); the convs
  nothing downstream convolves again (the heads) return float32, so the peak picking, top-k and box
  arithmetic after them run in float32 as in TF.js (heads computed in float32 measured no more
  accurate against TF.js, 0.96 vs 1.03 px and 0.035 on scores, and ~6 ms slower).

A node whose value is fused into its consumer can no longer be fetched (UserError naming it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from stages.detect.tfjs.kernels import _as_nchw, _tf, top_k_fast
from stages.detect.tfjs.ops import ConvSpec, _activation, conv_spec
from stages.detect.tfjs.types import OpFn, Value, _Node

if TYPE_CHECKING:
    from stages.detect.tfjs.graph import GraphModel

VARIANTS: dict[str, torch.dtype | None] = {"reference": None, "fast": torch.float32, "bf16": torch.bfloat16}

_CONV_OPS = {"_FusedConv2D": (False, True), "Conv2D": (False, False), "FusedDepthwiseConv2dNative": (True, True),
             "DepthwiseConv2dNative": (True, False)}
# TF activation -> oneDNN post-op (attr, scalars); others run after the conv as the reference does
_POST_OPS: dict[str | None, tuple[str, list[float]]] = {None: ("none", []), "Relu": ("relu", []),
                                                         "Relu6": ("hardtanh", [0.0, 6.0]),
                                                         "Sigmoid": ("sigmoid", []), "Tanh": ("tanh", [])}
_HARD_SWISH = "_HardSwish"  # the op name a matched hard-swish pattern gets
_PEAKS = "_Peaks"  # and CenterNet's peak mask, x * Cast(Equal(x, MaxPool(x)))


@dataclass
class _Conv:
    """A conv as it will run: its spec, the node inputs it reads, and the epilogue fused into it."""

    spec: ConvSpec
    inputs: list[tuple[str, int]]  # [conv input] or [conv input, residual]
    act: str | None  # TF activation name applied in the conv
    scale: float = 1.0  # multiplies the activated output (hard-swish's 6c)
    in_scale: float = 1.0  # folded into the weights: the input arrives divided by it
    add: bool = False  # inputs[1] is added before the activation
    dtype: torch.dtype = torch.float32
    out_float: bool = False  # return float32 (a bfloat16 head)
    node: _Node | None = field(default=None, repr=False)


def _const_scalar(model: GraphModel, ref: tuple[str, int]) -> float | None:
    v = model.const_value(ref)
    return float(v.reshape(-1)[0]) if v is not None and v.size == 1 else None


def _consumers(nodes: dict[str, _Node], fused: set[str] | frozenset = frozenset()) -> dict[str, list[str]]:
    """The nodes reading each node, fused-away ones left out."""
    out: dict[str, list[str]] = {name: [] for name in nodes}
    for n in nodes.values():
        if n.name in fused:
            continue
        for src, _ in n.inputs:
            out[src].append(n.name)
    return out


def _match_hard_swish(model: GraphModel, nodes: dict[str, _Node], users: dict[str, list[str]], node: _Node
                      ) -> tuple[tuple[str, int], float, list[str]] | None:
    """(x, 6c, the pattern's inner nodes) if `node` is Mul(Mul(c, x), Relu6(Add(x, 3)))."""
    if node.op != "Mul" or len(node.inputs) != 2:
        return None
    a, b = (nodes[s] for s, _ in node.inputs)
    if a.op == "Relu6":
        a, b = b, a
    if a.op != "Mul" or b.op != "Relu6" or len(a.inputs) != 2 or len(b.inputs) != 1:
        return None
    add = nodes[b.inputs[0][0]]
    if add.op not in ("Add", "AddV2") or len(add.inputs) != 2:
        return None
    c_refs = [(r, _const_scalar(model, r)) for r in a.inputs]
    three = [(r, _const_scalar(model, r)) for r in add.inputs]
    cx = [r for r, v in c_refs if v is None]
    ax = [r for r, v in three if v is None]
    c = next((v for _, v in c_refs if v is not None), None)
    if len(cx) != 1 or len(ax) != 1 or cx[0] != ax[0] or c is None or [v for _, v in three if v is not None] != [3.0]:
        return None
    inner = [a.name, b.name, add.name]
    if any(users[n] != [u] for n, u in zip(inner, (node.name, node.name, b.name), strict=True)):
        return None
    return cx[0], 6.0 * c, inner


def _match_peaks(nodes: dict[str, _Node], users: dict[str, list[str]], node: _Node) -> tuple[str, list[str]] | None:
    """(the MaxPool node, the pattern's inner nodes) if `node` is Mul(x, Cast(Equal(x, MaxPool(x))))."""
    if node.op != "Mul" or len(node.inputs) != 2:
        return None
    a, b = node.inputs
    if nodes[a[0]].op == "Cast":
        a, b = b, a
    cast = nodes[b[0]]
    if cast.op != "Cast" or len(cast.inputs) != 1 or nodes[cast.inputs[0][0]].op != "Equal":
        return None
    eq = nodes[cast.inputs[0][0]]
    if len(eq.inputs) != 2 or a not in eq.inputs:
        return None
    pool = nodes[next(r for r in eq.inputs if r != a)[0]] if eq.inputs[0] != eq.inputs[1] else None
    if pool is None or pool.op != "MaxPool" or pool.inputs[:1] != [a]:
        return None
    inner = [cast.name, eq.name, pool.name]
    if any(users[n] != [u] for n, u in zip(inner, (node.name, cast.name, eq.name), strict=True)):
        return None
    return pool.name, inner


def optimize(model: GraphModel, variant: str) -> tuple[dict[str, _Node], dict[str, OpFn], set[str]]:
    """The rewritten nodes, their closures and the names fused away, for `variant` ('fast' or 'bf16')."""
    dtype = VARIANTS[variant]
    assert dtype is not None
    exact = dtype == torch.float32  # float32 keeps TF's hard-swish arithmetic: its rounding, not hardswish's
    nodes = dict(model.nodes)
    fns = dict(model._fns)
    fused: set[str] = set()
    keep = set(model.outputs)
    users = _consumers(nodes)
    scales: dict[str, float] = {}  # hard-swish nodes -> their output scale
    for node in list(nodes.values()):
        m = _match_hard_swish(model, nodes, users, node)
        if m is not None and not keep & set(m[2]):
            x, scale, inner = m
            nodes[node.name] = replace(node, op=_HARD_SWISH, inputs=[x], attr={})
            scales[node.name] = scale
            fused.update(inner)
    users = _consumers(nodes, fused)
    for node in list(nodes.values()):
        p = _match_peaks(nodes, users, node)
        if p is not None and not keep & set(p[1]):
            pool, inner = p
            nodes[node.name] = replace(node, op=_PEAKS, inputs=node.inputs[:1] if nodes[node.inputs[0][0]].op != "Cast"
                                       else node.inputs[1:], attr={})
            fns[node.name] = _peaks_op(model._fns[pool])
            fused.update(inner)
    users = _consumers(nodes, fused)
    convs: dict[str, _Conv] = {}
    for node in nodes.values():
        if node.op in _CONV_OPS:
            depthwise, is_fused = _CONV_OPS[node.op]
            spec = conv_spec(node, model, depthwise, is_fused)
            convs[node.name] = _Conv(spec, node.inputs[:1], spec.act, node=node)
    # epilogues: a conv without activation read only by a Relu, Relu6, hard-swish or Add is done by that node
    for name, conv in list(convs.items()):
        readers = users[name]
        if conv.act is not None or len(readers) != 1 or name in keep:
            continue
        e = nodes[readers[0]]
        if e.name in convs:
            continue
        if e.op in ("Relu", "Relu6") or (e.op == _HARD_SWISH and not exact):
            act, scale, extra = ("HardSwish" if e.op == _HARD_SWISH else e.op), scales.pop(e.name, 1.0), []
        elif e.op in ("Add", "AddV2") and len(e.inputs) == 2 and e.inputs[0] != e.inputs[1] \
                and not any(nodes[s].op == "Const" for s, _ in e.inputs):
            act, scale, extra = None, 1.0, [r for r in e.inputs if r[0] != name]
        else:
            continue
        del convs[name]
        convs[e.name] = replace(conv, inputs=conv.inputs + extra, act=act, scale=scale, add=bool(extra))
        nodes[e.name] = replace(e, inputs=conv.inputs + extra)
        fused.add(name)
    users = _consumers(nodes, fused)
    # hard-swish's scale into the weights of the convs reading it, when only convs read it (as their input 0)
    for name in [] if exact else [n for n in convs if convs[n].scale != 1.0] + list(scales):
        readers = users[name]
        if readers and name not in keep and all(r in convs and convs[r].inputs[0][0] == name
                                                and (not convs[r].add or convs[r].inputs[1][0] != name)
                                                for r in readers):
            s = convs[name].scale if name in convs else scales[name]
            for r in readers:
                convs[r].in_scale *= s
            if name in convs:
                convs[name].scale = 1.0
            else:
                scales[name] = 1.0
    heads = _without_conv_downstream(nodes, users, set(convs))
    for name, conv in convs.items():
        conv.dtype, conv.out_float = dtype, name in heads
        fns[name] = _conv_op(conv, model)
    for name, scale in scales.items():
        fns[name] = _tf_hard_swish_op(scale / 6.0) if exact else _hard_swish_op(scale)
    for node in nodes.values():
        if node.op == "Sigmoid" and node.name not in fused:
            fns[node.name] = _sigmoid_op
        elif node.op == "TopKV2" and model.const_value(node.inputs[1]) is not None:
            fns[node.name] = _top_k_op(int(model.const_value(node.inputs[1]).reshape(-1)[0]))
    for name in fused:
        fns.pop(name, None)
    return nodes, fns, fused


def _without_conv_downstream(nodes: dict[str, _Node], users: dict[str, list[str]], convs: set[str]) -> set[str]:
    """The convs whose output no other conv reads, however indirectly."""
    feeds: dict[str, bool] = {}  # node -> some conv reads its output, however indirectly
    for root in convs:
        stack = [(root, False)]
        while stack:  # iterative post-order (graphs are deep), each node expanded once: residual
            n, done = stack.pop()  # joins reached by many paths must not be walked once per path
            if n in feeds:
                continue
            if done:
                feeds[n] = any(u in convs or feeds[u] for u in users[n])
                continue
            stack.append((n, True))
            stack.extend((u, False) for u in users[n] if u not in feeds)
    return {c for c in convs if not feeds[c]}


_SIGMOID_FLOOR = -87.0  # sigmoid(-87) = 1.6e-38, the smallest normal float32 is 1.2e-38


def _sigmoid_op(args: list[Value]) -> list[Value]:
    """Sigmoid with logits floored at -87: no denormal outputs (CenterNet's background logits reach them,
    and every later pass over denormals is 3-4x slower: measured, max-pool 5.2 vs 1.5 ms); values under
    2e-38 change by less than 2e-38."""
    t, nchw = args[0]
    return [(torch.sigmoid(t.clamp_min(_SIGMOID_FLOOR)), nchw)]


def _top_k_op(k: int) -> OpFn:
    def op(args: list[Value]) -> list[Value]:
        vals, idx = top_k_fast(_tf(args[0]), k)
        return [(vals, False), (idx, False)]
    return op


def _peaks_op(pool: OpFn) -> OpFn:
    """x where x equals its max-pool, else 0: TF's Mul/Cast/Equal in one pass (a Cast of a bool is 0 or 1)."""
    def op(args: list[Value]) -> list[Value]:
        t, nchw = args[0]
        m, _ = pool([args[0]])[0]
        return [(torch.where(t == m, t, torch.zeros((), dtype=t.dtype)), nchw)]
    return op


def _tf_hard_swish_op(c: float) -> OpFn:
    """(c * x) * relu6(x + 3) in TF's order (bit for bit the graph's four ops), in three passes."""
    c32 = torch.tensor(c, dtype=torch.float32)

    def op(args: list[Value]) -> list[Value]:
        t, nchw = args[0]
        return [(torch.mul(c32, t).mul_(torch.add(t, 3.0).clamp_(0.0, 6.0)), nchw)]
    return op


def _hard_swish_op(scale: float) -> OpFn:
    def op(args: list[Value]) -> list[Value]:
        t, nchw = args[0]
        y = F.hardswish(t)
        return [(y.mul_(scale) if scale != 1.0 else y, nchw)]
    return op


def _conv_op(conv: _Conv, model: GraphModel) -> OpFn:
    spec, dtype = conv.spec, conv.dtype
    weight = spec.weight * conv.in_scale if conv.in_scale != 1.0 else spec.weight
    weight = weight.to(dtype).contiguous()
    bias = spec.bias.to(dtype) if spec.bias is not None else None
    attr, scalars = _POST_OPS.get(conv.act, ("none", []))
    if conv.act == "HardSwish":
        attr, scalars = "hardswish", []
    post: Callable[[torch.Tensor], torch.Tensor] | None = None
    if conv.act not in _POST_OPS and conv.act != "HardSwish":
        assert conv.node is not None
        post = _activation(conv.node, conv.act, spec.alpha)
    scale, add, cin, out_float = conv.scale, conv.add, spec.cin, conv.out_float
    pointwise = torch.ops.mkldnn._convolution_pointwise
    stride, dilation = list(spec.stride), list(spec.dilation)

    def op(args: list[Value]) -> list[Value]:
        x = _as_nchw(args[0])
        if x.dtype != dtype:
            x = x.to(dtype)
        groups = x.shape[1] if spec.depthwise else x.shape[1] // cin
        t, b, left, r = spec.pads(x.shape[2], x.shape[3])
        if t == b and left == r:
            pad = [t, left]
        else:
            x, pad = F.pad(x, (left, r, t, b)), [0, 0]
        if add:
            other = _as_nchw(args[1]).to(dtype)
            if tuple(other.shape) == _out_shape(x, weight, pad, spec):  # residual fused: oneDNN's binary post-op
                y = pointwise.binary(x, other, weight, bias, pad, stride, dilation, groups, "add", None, None, [],
                                     None)
            else:  # a broadcasting add
                y = pointwise(x, weight, bias, pad, stride, dilation, groups, "none", [], None) + other
        else:
            y = pointwise(x, weight, bias, pad, stride, dilation, groups, attr, scalars, None)
        if post is not None:
            y = post(y)
        if scale != 1.0:
            y = y.mul_(scale)
        return [(y.float() if out_float else y, True)]
    return op


def _out_shape(x: torch.Tensor, weight: torch.Tensor, pad: list[int], spec: ConvSpec) -> tuple[int, ...]:
    """The NCHW shape of conv(x) with symmetric `pad`."""
    dims = []
    for i in (0, 1):
        eff = (weight.shape[2 + i] - 1) * spec.dilation[i] + 1
        dims.append((x.shape[2 + i] + 2 * pad[i] - eff) // spec.stride[i] + 1)
    return (x.shape[0], weight.shape[0], *dims)
