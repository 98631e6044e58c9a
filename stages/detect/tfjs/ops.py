"""Op builders: one per TF op type, turning a graph node into a compiled closure."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import torch
import torch.nn.functional as F

from stages.detect.tfjs.kernels import (
    _as_nchw,
    _binary,
    _floor_div,
    _floor_mod,
    _lift,
    _tf,
    _unary,
    resize_bilinear,
    same_pads,
    strided_slice,
    top_k,
)
from stages.detect.tfjs.types import (
    _NHWC_TO_NCHW_AXIS,
    _PASS_THROUGH,
    OpFn,
    Value,
    _a_bool,
    _a_float,
    _a_int,
    _a_ints,
    _a_str,
    _a_strs,
    _a_type,
    _CompileError,
    _Node,
    _torch_dtype,
)

if TYPE_CHECKING:
    from stages.detect.tfjs.graph import GraphModel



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


@dataclass
class ConvSpec:
    """A conv node's compile-time parts: torch weights (OIHW, depthwise as groups), padding, fused epilogue."""

    depthwise: bool
    weight: torch.Tensor  # float32 [O, I/groups, kh, kw]
    bias: torch.Tensor | None
    alpha: torch.Tensor | None  # Prelu slopes
    act: str | None  # TF's fused activation name
    cin: int  # filter input channels (TF's in_channels per group)
    stride: tuple[int, int]
    dilation: tuple[int, int]
    padding: str  # SAME, VALID or EXPLICIT
    explicit: list[int]
    _pads: dict[tuple[int, int], tuple[int, int, int, int]] = field(default_factory=dict)

    def pads(self, h: int, w: int) -> tuple[int, int, int, int]:
        """(top, bottom, left, right) for an h x w input."""
        if (h, w) not in self._pads:
            kh, kw = self.weight.shape[2], self.weight.shape[3]
            if self.padding == "SAME":
                self._pads[(h, w)] = same_pads(h, kh, self.stride[0], self.dilation[0]) + \
                    same_pads(w, kw, self.stride[1], self.dilation[1])
            elif self.padding == "EXPLICIT":
                e = self.explicit
                self._pads[(h, w)] = (e[2], e[3], e[4], e[5])
            else:
                self._pads[(h, w)] = (0, 0, 0, 0)
        return self._pads[(h, w)]


def conv_spec(node: _Node, model: GraphModel, depthwise: bool, fused: bool) -> ConvSpec:
    """Parse and check a (fused, depthwise) conv node; _CompileError names the bad attribute."""
    _check_inputs(node, 2)
    attr = node.attr
    fmt = _a_str(attr, "data_format", "NHWC")
    if fmt != "NHWC":
        raise _CompileError(f"data_format {fmt}")
    strides = _a_ints(attr, "strides", (1, 1, 1, 1))
    dil = _a_ints(attr, "dilations", (1, 1, 1, 1))
    if len(strides) != 4 or strides[0] != 1 or strides[3] != 1 or len(dil) != 4 or dil[0] != 1 or dil[3] != 1:
        raise _CompileError(f"strides {strides} / dilations {dil}")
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
    _activation(node, act, alpha)  # refuse an unsupported activation at compile time
    return ConvSpec(depthwise, weight, bias, alpha, act, cin, (strides[1], strides[2]), (dil[1], dil[2]), padding,
                    explicit)


def _conv_builder(depthwise: bool, fused: bool) -> Callable[[_Node, GraphModel], OpFn]:
    def build(node: _Node, model: GraphModel) -> OpFn:
        spec = conv_spec(node, model, depthwise, fused)
        weight, bias, stride, dilation, cin = spec.weight, spec.bias, spec.stride, spec.dilation, spec.cin
        activate = _activation(node, spec.act, spec.alpha)

        def op(args: list[Value]) -> list[Value]:
            x = _as_nchw(args[0])
            c = x.shape[1]
            groups = c if depthwise else c // cin
            t, b, left, r = spec.pads(x.shape[2], x.shape[3])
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
