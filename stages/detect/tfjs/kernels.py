"""Tensor kernels with TF semantics: layouts, element-wise ops, SAME padding, ResizeBilinear,
StridedSlice, TopKV2."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from stages.detect.tfjs.types import OpFn, Value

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


def _top_k_row_np(a: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact top-k of a 1-D float row in TF.js's order (ties by the lower index), in numpy.

    A strided sample's k-th largest value t bounds the row's k-th largest from below: if at least k
    elements exceed t the top k are among them; otherwise they are all of those plus the lowest-index
    elements equal to t (at least k elements are >= t: the sample's top k). Only the candidates are
    sorted. A sample that leaves too many candidates falls back to the exact k-th value (np.partition).
    """
    n = a.size
    sample = a[:: max(1, n // (k * 64))]
    t = np.partition(sample, sample.size - k)[sample.size - k] if sample.size >= k else np.partition(a, n - k)[n - k]
    above = np.flatnonzero(a > t)
    if above.size > 64 * k * 8:
        t = np.partition(a, n - k)[n - k]
        above = np.flatnonzero(a > t)
    idx = above if above.size >= k else np.concatenate([above, np.flatnonzero(a == t)[: k - above.size]])
    vals = a[idx]
    order = np.argsort(-vals, kind="stable")[:k]
    return vals[order], idx[order]


def top_k_fast(x: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """`top_k` (the same values, indices and order) in a few numpy passes: the faster variants' TopKV2.

    The reference's `top_k` falls back to torch.topk and, on ties, a full stable sort whenever its
    sample misleads it, as on CenterNet's sparse peak map (measured 16 ms per 512x512 frame; this: ~2).
    """
    n = x.shape[-1]
    if k > n:
        raise ValueError(f"TopKV2: k={k} is larger than the last dimension {n}")
    if k == 0 or x.dtype not in (torch.float32, torch.float64):
        return top_k(x, k)
    rows = x.reshape(-1, n).contiguous().numpy()
    if np.isnan(rows).any():
        return top_k(x, k)
    got = [_top_k_row_np(r, k) for r in rows]
    vals = torch.from_numpy(np.stack([g[0] for g in got])).reshape(*x.shape[:-1], k)
    idx = torch.from_numpy(np.stack([g[1] for g in got]).astype(np.int32)).reshape(*x.shape[:-1], k)
    return vals, idx
