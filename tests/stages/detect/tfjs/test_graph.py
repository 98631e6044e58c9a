"""The TF.js graph runner: human's CenterNet against TF.js reference outputs, and tricky ops against numpy.

The fixtures are TF.js 4.22 (pure-JS CPU backend) outputs written by tools/tfjs_reference/make_fixtures.py;
Node is never needed here.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.errors import UserError
from stages.detect.centernet_model import COCO_LABELS, DETECTIONS, centernet_raw, load_centernet
from stages.detect.tfjs import GraphModel, resize_bilinear, same_pads, strided_slice, top_k
from tools.reference_check import FIXTURES, INDOOR_LABELS, fixture_errors

TOL = 1e-3
# wh is 16x a float32 conv output of magnitude up to ~18 at the end of ~60 convs; TF.js and torch accumulate
# in different orders and differ by up to ~1e-3 absolute there (relative 4e-6). Running the whole graph in
# float64 lands ~4e-3 from TF.js, i.e. TF.js's own float32 rounding is that large, so 1e-3 cannot be
# promised for wh across thread counts and CPUs: it gets 2.5x that.
WH_TOL = 2.5e-3


# ---------------------------------------------------------------- the real model vs TF.js


@pytest.fixture(scope="module")
def centernet() -> GraphModel:
    try:
        return load_centernet()
    except UserError as exc:  # the install step did not run: say so instead of failing obscurely
        pytest.fail(str(exc))


@pytest.mark.parametrize("name", ["render_a", "render_b", "noise", "gradient"])
def test_matches_tfjs(centernet: GraphModel, fixtures: dict, name: str) -> None:
    err = fixture_errors(centernet, fixtures[name])
    assert err["classes"] == 0, err
    assert err["scores"] < TOL, err
    assert err["boxes"] < TOL, err
    assert err["keypoints"] < TOL, err
    assert err["wh"] < WH_TOL, err


def test_centernet_raw_resizes_like_human(centernet: GraphModel, fixtures: dict) -> None:
    """A 320x240 frame: TF.js resized it with tf.image.resizeBilinear before the model; so does centernet_raw."""
    fix = fixtures["render_small"]
    assert fix.rgb.shape == (240, 320, 3)
    det = centernet_raw(centernet, fix.rgb)
    assert det.shape == (100, 6) and det.dtype == np.float32
    np.testing.assert_array_equal(det[:, 5], fix.ref["detections"][:, 5])
    assert np.abs(det[:, :5] - fix.ref["detections"][:, :5]).max() < TOL


@pytest.mark.parametrize("name", ["render_a", "render_b"])
def test_rendered_view_has_a_plausible_detection(centernet: GraphModel, fixtures: dict, name: str) -> None:
    det = centernet_raw(centernet, fixtures[name].rgb)
    found = [(COCO_LABELS[int(c)], float(s)) for *_, s, c in det if s > 0.3]
    assert any(label in INDOOR_LABELS for label, _ in found), found
    assert np.all(np.diff(det[:, 4]) <= 0)  # sorted by score
    assert np.all((det[:, 5] >= 0) & (det[:, 5] < 80))


def test_smaller_input_size_retargets_the_graph(fixtures: dict) -> None:
    """Experimental: the fully convolutional net at 320x320 (the graph's baked 512 geometry patched)."""
    try:
        model = load_centernet(input_size=320)
    except UserError as exc:
        pytest.fail(str(exc))
    got = model.run({"tower_0/images": np.zeros((1, 320, 320, 3), np.float32)}, [DETECTIONS, "tower_0/keypoints"])
    assert got[DETECTIONS].shape == (1, 100, 6) and got["tower_0/keypoints"].shape == (1, 80, 80, 80)
    det = centernet_raw(model, fixtures["render_a"].rgb)
    assert det[:, :4].max() <= 330 and det[0, 4] > 0.3 and COCO_LABELS[int(det[0, 5])] in INDOOR_LABELS
    with pytest.raises(UserError, match="multiple of 32"):
        load_centernet(input_size=300)


def test_fixture_provenance() -> None:
    meta = json.loads((FIXTURES / "meta.json").read_text())
    assert meta["tfjs"] == "4.22.0" and meta["tfjs_backend"] == "cpu"
    assert sum(p.stat().st_size for p in FIXTURES.iterdir()) < 3.5e6


def test_coco_labels() -> None:
    assert len(COCO_LABELS) == 80 and len(set(COCO_LABELS)) == 80
    assert COCO_LABELS[:3] == ("person", "bicycle", "car") and COCO_LABELS[-1] == "toothbrush"
    assert COCO_LABELS.index("couch") == 57 and COCO_LABELS.index("tv") == 62


def test_only_the_needed_subgraph_runs(centernet: GraphModel) -> None:
    x = np.zeros((1, 512, 512, 3), np.float32)
    plan = centernet._plan(("tower_0/MobilenetV3/Conv/BatchNorm/FusedBatchNorm",), ("tower_0/images",))
    assert len(plan.steps) == 1
    got = centernet.run({"tower_0/images": x}, ["tower_0/TopKV2:1", DETECTIONS])
    assert got["tower_0/TopKV2:1"].dtype == np.int32 and got["tower_0/TopKV2:1"].shape == (1, 100)
    with pytest.raises(UserError, match="has shape"):
        centernet.run({"tower_0/images": np.zeros((1, 256, 256, 3), np.float32)}, [DETECTIONS])
    with pytest.raises(UserError, match="not given"):
        centernet.run({}, [DETECTIONS])


# ---------------------------------------------------------------- resize vs TF.js and vs the TF definition


def test_resize_matches_tfjs() -> None:
    with np.load(FIXTURES / "resize.npz") as z:
        ref = {k: z[k] for k in z.files}
    meta = json.loads((FIXTURES / "meta.json").read_text())["resize_modes"]
    src = torch.from_numpy(ref.pop("src")).float().unsqueeze(0).permute(0, 3, 1, 2)
    assert len(ref) == 12
    for key, want in ref.items():
        mode, size = key.split("_")
        h, w = (int(v) for v in size.split("x"))
        flags = meta[mode]
        for fast in (True, False):
            got = resize_bilinear(src, (h, w), flags["alignCorners"], flags["halfPixelCenters"], fast=fast)
            err = np.abs(got.permute(0, 2, 3, 1)[0].numpy() - want).max()
            assert err < 1e-4, (key, fast, err)


def _resize_tf(x: np.ndarray, oh: int, ow: int, align: bool, half: bool) -> np.ndarray:
    """TF's ResizeBilinear, straight from its definition, on one HWC image in float64."""
    h, w = x.shape[:2]

    def axis(n: int, o: int) -> list[tuple[int, int, float]]:
        scale = (n - 1) / (o - 1) if align and o > 1 else n / o
        out = []
        for d in range(o):
            s = (d + 0.5) * scale - 0.5 if half else d * scale
            lo = int(np.floor(s))
            frac = s - lo
            out.append((min(max(lo, 0), n - 1), min(max(lo + 1, 0), n - 1), frac))
        return out

    y = np.zeros((oh, ow, x.shape[2]))
    for i, (y0, y1, fy) in enumerate(axis(h, oh)):
        for j, (x0, x1, fx) in enumerate(axis(w, ow)):
            top = x[y0, x0] + (x[y0, x1] - x[y0, x0]) * fx
            bottom = x[y1, x0] + (x[y1, x1] - x[y1, x0]) * fx
            y[i, j] = top + (bottom - top) * fy
    return y


@pytest.mark.parametrize("align,half", [(False, False), (True, False), (False, True)])
@pytest.mark.parametrize("size", [(5, 7, 9, 4), (3, 3, 6, 6), (4, 6, 2, 3), (4, 4, 8, 8), (1, 5, 3, 1)])
def test_resize_bilinear_matches_tf_definition(align: bool, half: bool, size: tuple[int, int, int, int]) -> None:
    h, w, oh, ow = size
    x = np.random.default_rng(h * 100 + w).uniform(-5, 5, (h, w, 2))
    want = _resize_tf(x, oh, ow, align, half)
    attr = {"align_corners": {"b": align}, "half_pixel_centers": {"b": half}}
    model = _graph([_placeholder("x", [1, h, w, 2]), _node("r", "ResizeBilinear", ["x", "size"], attr)],
                   {"size": np.array([oh, ow], np.int32)})
    got = model.run({"x": x[None].astype(np.float32)}, ["r"])["r"][0]
    np.testing.assert_allclose(got, want, atol=1e-5)
    for fast in (True, False):
        direct = resize_bilinear(torch.from_numpy(x).float().permute(2, 0, 1)[None], (oh, ow), align, half, fast)
        np.testing.assert_allclose(direct[0].permute(1, 2, 0).numpy(), want, atol=1e-5)


def test_legacy_resize_is_not_torch_half_pixel() -> None:
    """TF's default maps dst to dst*in/out; torch's align_corners=False is half-pixel: they differ."""
    x = torch.arange(4.0).view(1, 1, 1, 4)
    assert resize_bilinear(x, (1, 8)).flatten().tolist() == [0, 0.5, 1, 1.5, 2, 2.5, 3, 3]
    assert resize_bilinear(x, (1, 8), half_pixel_centers=True).flatten().tolist() == \
        [0, 0.25, 0.75, 1.25, 1.75, 2.25, 2.75, 3]


# ---------------------------------------------------------------- synthetic graphs for the tricky ops


def _b64(s: str) -> str:
    return base64.b64encode(s.encode()).decode()


def _ints(*v: int) -> dict:
    return {"list": {"i": [str(i) for i in v]}}


def _node(name: str, op: str, inputs: list[str], attr: dict | None = None) -> dict:
    return {"name": name, "op": op, "input": inputs, "attr": attr or {}}


def _placeholder(name: str, shape: list[int], dtype: str = "DT_FLOAT") -> dict:
    return _node(name, "Placeholder", [], {"shape": {"shape": {"dim": [{"size": str(d)} for d in shape]}},
                                           "dtype": {"type": dtype}})


def _graph(nodes: list[dict], consts: dict[str, np.ndarray], float16: bool = False) -> GraphModel:
    """A GraphModel from nodes plus constants, through a real manifest and weight bytes."""
    specs, data = [], b""
    for name, arr in consts.items():
        arr = np.asarray(arr)
        if arr.dtype == np.int32:
            specs.append({"name": name, "shape": list(arr.shape), "dtype": "int32"})
            data += arr.astype("<i4").tobytes()
        elif float16:
            specs.append({"name": name, "shape": list(arr.shape), "dtype": "float32",
                          "quantization": {"dtype": "float16", "original_dtype": "float32"}})
            data += arr.astype("<f2").tobytes()
        else:
            specs.append({"name": name, "shape": list(arr.shape), "dtype": "float32"})
            data += arr.astype("<f4").tobytes()
    const_nodes = [_node(n, "Const", [], {"dtype": {"type": "DT_INT32" if np.asarray(a).dtype == np.int32
                                                    else "DT_FLOAT"}}) for n, a in consts.items()]
    spec = {"format": "graph-model", "modelTopology": {"node": const_nodes + nodes},
            "weightsManifest": [{"paths": ["w.bin"], "weights": specs}]}
    return GraphModel.from_spec(spec, data, "test.json")


def _conv_ref(x: np.ndarray, w: np.ndarray, stride: int, pads: tuple[int, int, int, int],
              depthwise: bool = False) -> np.ndarray:
    """NHWC conv by explicit loops over output pixels (float64); pads = top, bottom, left, right."""
    t, b, left, r = pads
    xp = np.pad(x.astype(np.float64), ((0, 0), (t, b), (left, r), (0, 0)))
    kh, kw = w.shape[:2]
    oh, ow = (xp.shape[1] - kh) // stride + 1, (xp.shape[2] - kw) // stride + 1
    out = []
    for i in range(oh):
        row = []
        for j in range(ow):
            win = xp[0, i * stride:i * stride + kh, j * stride:j * stride + kw]  # kh, kw, C
            if depthwise:  # w: kh, kw, C, M -> output c*M + m
                row.append(np.einsum("hwc,hwcm->cm", win, w).reshape(-1))
            else:
                row.append(np.einsum("hwc,hwco->o", win, w))
        out.append(row)
    return np.array(out)[None]


@pytest.mark.parametrize("hw", [(5, 6), (6, 6), (7, 8)])
def test_conv_same_padding_stride_2(hw: tuple[int, int]) -> None:
    h, w = hw
    rng = np.random.default_rng(h * w)
    x = rng.normal(size=(1, h, w, 2)).astype(np.float32)
    k = rng.normal(size=(3, 3, 2, 3)).astype(np.float32)
    bias = rng.normal(size=3).astype(np.float32)
    dk = rng.normal(size=(5, 5, 2, 2)).astype(np.float32)
    conv = {"strides": _ints(1, 2, 2, 1), "padding": {"s": _b64("SAME")}, "data_format": {"s": _b64("NHWC")},
            "dilations": _ints(1, 1, 1, 1)}
    fused = {**conv, "fused_ops": {"list": {"s": [_b64("BiasAdd"), _b64("Relu6")]}}, "num_args": {"i": "1"}}
    model = _graph([_placeholder("x", [1, h, w, 2]),
                    _node("c", "Conv2D", ["x", "k"], conv),
                    _node("f", "_FusedConv2D", ["x", "k", "bias"], fused),
                    _node("d", "DepthwiseConv2dNative", ["x", "dk"], conv)],
                   {"k": k, "bias": bias, "dk": dk})
    got = model.run({"x": x}, ["c", "f", "d"])
    pads = same_pads(h, 3, 2) + same_pads(w, 3, 2)
    assert pads == {(5, 6): (1, 1, 0, 1), (6, 6): (0, 1, 0, 1), (7, 8): (1, 1, 0, 1)}[hw]  # odd pixel after
    want = _conv_ref(x, k, 2, pads)
    assert got["c"].shape == (1, -(-h // 2), -(-w // 2), 3)
    np.testing.assert_allclose(got["c"], want, atol=1e-5)
    np.testing.assert_allclose(got["f"], np.clip(want + bias, 0, 6), atol=1e-5)
    dpads = same_pads(h, 5, 2) + same_pads(w, 5, 2)
    np.testing.assert_allclose(got["d"], _conv_ref(x, dk, 2, dpads, depthwise=True), atol=1e-5)


def test_max_pool_same_pads_with_minus_infinity() -> None:
    x = -np.abs(np.random.default_rng(3).normal(size=(1, 6, 5, 2))).astype(np.float32) - 1  # all negative
    attr = {"ksize": _ints(1, 3, 3, 1), "strides": _ints(1, 2, 2, 1), "padding": {"s": _b64("SAME")}}
    got = _graph([_placeholder("x", [1, 6, 5, 2]), _node("p", "MaxPool", ["x"], attr)], {}).run({"x": x}, ["p"])["p"]
    (t, b), (left, r) = (0, 1), (1, 1)  # TF SAME for 6 and 5 pixels, k=3, stride 2
    xp = np.pad(x, ((0, 0), (t, b), (left, r), (0, 0)), constant_values=-np.inf)
    want = np.array([[[xp[0, 2 * i:2 * i + 3, 2 * j:2 * j + 3].max(axis=(0, 1)) for j in range(3)]
                      for i in range(3)]])
    np.testing.assert_array_equal(got, want)


def test_floor_div_and_mod_follow_tf_on_negatives() -> None:
    a = np.array([7, -7, 7, -7, 0, -1, 6, -6], np.int32)
    b = np.array([3, 3, -3, -3, 3, 5, -3, 4], np.int32)
    model = _graph([_placeholder("a", [8], "DT_INT32"), _placeholder("b", [8], "DT_INT32"),
                    _node("d", "FloorDiv", ["a", "b"]), _node("m", "FloorMod", ["a", "b"]),
                    _placeholder("fa", [8]), _placeholder("fb", [8]),
                    _node("fd", "FloorDiv", ["fa", "fb"]), _node("fm", "FloorMod", ["fa", "fb"])], {})
    got = model.run({"a": a, "b": b, "fa": a.astype(np.float32) + 0.5, "fb": b.astype(np.float32)},
                    ["d", "m", "fd", "fm"])
    assert got["d"].tolist() == [2, -3, -3, 2, 0, -1, -2, -2]
    assert got["m"].tolist() == [1, 2, -2, -1, 0, 4, 0, 2]
    assert got["d"].dtype == np.int32 and got["m"].dtype == np.int32
    fa, fb = a.astype(np.float64) + 0.5, b.astype(np.float64)
    np.testing.assert_allclose(got["fd"], np.floor(fa / fb))
    np.testing.assert_allclose(got["fm"], np.mod(fa, fb), atol=1e-6)  # numpy's mod is TF's FloorMod


SLICES = [  # (begin, end, strides, begin_mask, end_mask, ellipsis_mask, new_axis_mask, shrink_axis_mask), numpy
    (([1, 0, 2], [2, 0, 3], [1, 1, 1], 0b010, 0b010, 0, 0, 0b101), lambda x: x[1, :, 2]),
    (([0, 1], [0, 3], [1, 1], 0, 0, 0, 0, 0b01), lambda x: x[0, 1:3]),
    (([0, 0], [0, 0], [1, -2], 0b10, 0b10, 0b01, 0, 0), lambda x: x[..., ::-2]),
    (([0, 0, 1, -1], [0, 0, 0, 0], [1, 1, 1, 1], 0b0001, 0b0101, 0, 0b0010, 0b1000), lambda x: x[:, None, 1:, -1]),
    (([-1, 2], [0, -1], [-1, 1], 0, 0, 0, 0, 0), lambda x: x[-1:0:-1, 2:-1]),
    (([0, 0, 0], [0, 0, 1], [1, 1, 1], 0b011, 0b011, 0, 0, 0), lambda x: x[:, :, 0:1]),  # the detector's pattern
    (([0, -2], [0, 0], [1, 1], 0, 0, 0b01, 0, 0b10), lambda x: x[..., -2]),
    (([5, 0], [-9, 0], [-2, 1], 0, 0b10, 0, 0, 0), lambda x: x[5:-9:-2, :]),
]


@pytest.mark.parametrize("case", range(len(SLICES)))
def test_strided_slice_masks(case: int) -> None:
    (begin, end, strides, bm, em, elm, nam, sam), numpy_index = SLICES[case]
    x = np.arange(2 * 3 * 4 * 5, dtype=np.float32).reshape(2, 3, 4, 5)
    want = numpy_index(x)
    got = strided_slice(torch.from_numpy(x), begin, end, strides, bm, em, elm, nam, sam)
    np.testing.assert_array_equal(got.numpy(), want)
    n = len(begin)
    attr = {k: {"i": str(v)} for k, v in zip(("begin_mask", "end_mask", "ellipsis_mask", "new_axis_mask",
                                                "shrink_axis_mask"), (bm, em, elm, nam, sam), strict=True)}
    model = _graph([_placeholder("x", [2, 3, 4, 5]), _node("s", "StridedSlice", ["x", "b", "e", "st"], attr)],
                   {"b": np.array(begin, np.int32).reshape(n), "e": np.array(end, np.int32),
                    "st": np.array(strides, np.int32)})
    np.testing.assert_array_equal(model.run({"x": x}, ["s"])["s"], want)  # rank-4 input: held as NCHW inside


def test_top_k_ties_take_the_lower_index() -> None:
    model = _graph([_placeholder("x", [1, 6]), _node("t", "TopKV2", ["x", "k"], {"sorted": {"b": True}})],
                   {"k": np.array(3, np.int32)})
    got = model.run({"x": np.array([[1, 0, 3, 3, 2, 3]], np.float32)}, ["t", "t:1"])
    assert got["t"].tolist() == [[3, 3, 3]] and got["t:1"].tolist() == [[2, 3, 5]]
    assert got["t:1"].dtype == np.int32
    rng = np.random.default_rng(0)
    sparse = np.where(rng.random((1, 300_000)) < 0.02, rng.random((1, 300_000)), 0)
    for row in (rng.integers(0, 7, (2, 200_000)), sparse, np.zeros((1, 150_000))):  # the fast path and fallbacks
        x = torch.from_numpy(row.astype(np.float32))
        vals, idx = top_k(x, 100)
        order = np.stack([np.lexsort((np.arange(row.shape[1]), -r))[:100] for r in row])
        np.testing.assert_array_equal(idx.numpy(), order)
        np.testing.assert_array_equal(vals.numpy(), np.take_along_axis(row, order, -1).astype(np.float32))


def test_layouts_mix_correctly() -> None:
    """A rank-4 input is held as NCHW: broadcasts, channel concat, spatial means, reshape and gather stay TF's."""
    rng = np.random.default_rng(5)
    x = rng.normal(size=(1, 4, 3, 2)).astype(np.float32)
    c = rng.normal(size=2).astype(np.float32)
    model = _graph([_placeholder("x", [1, 4, 3, 2]),
                    _node("add", "Add", ["x", "c"]),
                    _node("cat", "ConcatV2", ["add", "x", "ax"], {"N": {"i": "2"}}),
                    _node("mean", "Mean", ["cat", "hw"], {"keep_dims": {"b": True}}),
                    _node("mean2", "Mean", ["cat", "hw"], {"keep_dims": {"b": False}}),
                    _node("mul", "Mul", ["cat", "mean"]),
                    _node("flat", "Reshape", ["mul", "shape"]),
                    _node("g", "GatherV2", ["flat", "idx", "zero"], {"batch_dims": {"i": "0"}}),
                    _node("ed", "ExpandDims", ["g", "zero"]),
                    _node("eq", "Equal", ["x", "x"]),
                    _node("cast", "Cast", ["eq"], {"DstT": {"type": "DT_INT32"}})],
                   {"c": c, "ax": np.array(-1, np.int32), "hw": np.array([1, 2], np.int32),
                    "shape": np.array([-1, 4], np.int32), "idx": np.array([11, 0, 5], np.int32),
                    "zero": np.array(0, np.int32)})
    got = model.run({"x": x}, ["cat", "mean", "mean2", "flat", "ed", "cast"])
    cat = np.concatenate([x + c, x], axis=-1)
    mean = cat.mean(axis=(1, 2), keepdims=True)
    np.testing.assert_allclose(got["cat"], cat, atol=1e-6)
    np.testing.assert_allclose(got["mean"], mean, atol=1e-6)
    np.testing.assert_allclose(got["mean2"], cat.mean(axis=(1, 2)), atol=1e-6)
    np.testing.assert_allclose(got["flat"], (cat * mean).reshape(-1, 4), atol=1e-6)
    np.testing.assert_allclose(got["ed"], (cat * mean).reshape(-1, 4)[[11, 0, 5]][None], atol=1e-6)
    assert got["cast"].dtype == np.int32 and got["cast"].shape == (1, 4, 3, 2) and got["cast"].all()


def test_float16_weights_are_dequantised() -> None:
    k = np.array([[[[0.1, -2.5]]]], np.float32)  # 1x1x1x2
    conv = _node("c", "Conv2D", ["x", "k"], {"padding": {"s": _b64("VALID")}})
    model = _graph([_placeholder("x", [1, 2, 2, 1]), conv], {"k": k}, float16=True)
    got = model.run({"x": np.ones((1, 2, 2, 1), np.float32)}, ["c"])["c"]
    np.testing.assert_array_equal(got[0, 0, 0], k.astype(np.float16).astype(np.float32).reshape(2))


# ---------------------------------------------------------------- errors name the file, the node, the op


def test_unsupported_op_is_named() -> None:
    with pytest.raises(UserError, match=r"^test.json: unsupported op Foo in node bar$"):
        _graph([_placeholder("x", [1]), _node("bar", "Foo", ["x"])], {})


def test_unsupported_attr_is_named() -> None:
    attr = {"padding": {"s": _b64("SAME")}, "data_format": {"s": _b64("NCHW")}}
    with pytest.raises(UserError, match=r"test.json: node c \(Conv2D\): data_format NCHW"):
        _graph([_placeholder("x", [1, 2, 2, 1]), _node("c", "Conv2D", ["x", "k"], attr)],
               {"k": np.ones((1, 1, 1, 1), np.float32)})


def test_dangling_input_is_named() -> None:
    with pytest.raises(UserError, match="node r reads nope, which names no node"):
        _graph([_node("r", "Relu", ["nope"])], {})


def test_malformed_files_are_named(tmp_path: Path) -> None:
    bad = tmp_path / "model.json"
    bad.write_text("{not json")
    with pytest.raises(UserError, match=r"^model.json: cannot read the model json"):
        GraphModel.load(bad)
    bad.write_text(json.dumps({"format": "layers-model", "modelTopology": {"node": []}}))
    with pytest.raises(UserError, match="expected 'graph-model'"):
        GraphModel.load(bad)
    spec = {"format": "graph-model", "modelTopology": {"node": [_node("k", "Const", [])]},
            "weightsManifest": [{"paths": ["w.bin"], "weights": [{"name": "k", "shape": [4], "dtype": "float32"}]}]}
    bad.write_text(json.dumps(spec))
    with pytest.raises(UserError, match=r"cannot read weight shard w\.bin"):
        GraphModel.load(bad)
    (tmp_path / "w.bin").write_bytes(b"\0" * 12)
    with pytest.raises(UserError, match=r"model.json \(w.bin\): weight data too short: k"):
        GraphModel.load(bad)
    (tmp_path / "w.bin").write_bytes(b"\0" * 20)
    with pytest.raises(UserError, match="hold 20 bytes but the manifest describes 16"):
        GraphModel.load(bad)
    (tmp_path / "w.bin").write_bytes(np.arange(4, dtype="<f4").tobytes())
    assert GraphModel.load(bad).run({}, ["k"])["k"].tolist() == [0, 1, 2, 3]


def test_runtime_failure_names_the_node() -> None:
    model = _graph([_placeholder("x", [-1, 3]), _node("r", "Reshape", ["x", "s"])], {"s": np.array([5], np.int32)})
    with pytest.raises(UserError, match=r"test.json: node r \(Reshape\) failed"):
        model.run({"x": np.zeros((2, 3), np.float32)}, ["r"])
