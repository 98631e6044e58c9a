"""The faster runner variants (stages.detect.tfjs.fast): CenterNet against the TF.js fixtures, the
rewrites on a small synthetic block against the reference variant, and variant selection."""

from __future__ import annotations

import base64

import numpy as np
import pytest
import torch

from pipeline.errors import UserError
from stages.detect import centernet
from stages.detect.centernet import RUNNER_NAMES, RUNNERS, CenterNetDetector, resolve_runner
from stages.detect.centernet_model import DETECTIONS, KEYPOINTS, WH, load_centernet
from stages.detect.cpu_bf16 import bf16_convolutions
from stages.detect.tfjs import GraphModel
from tools.reference_check import fixture_errors

TOL = 1e-3  # as the reference runner: boxes, scores, keypoints
WH_TOL = 2.5e-3  # as the reference runner (see test_graph: accumulation order, TF.js's own rounding)
# bfloat16 (8 mantissa bits) features, float32 heads: measured on the fixtures 3.5e-2 on scores and
# 0.96 px on boxes of the detections TF.js scores >= 0.25 (bench.detector_variants); bounded at 2x that.
BF16_SCORE_TOL = 0.07
BF16_BOX_TOL = 2.0
# oneDNN refuses bf16 convolutions on an AVX2-only CPU (one of the machines this project runs on)
needs_bf16 = pytest.mark.skipif(not bf16_convolutions(), reason="this CPU cannot run bfloat16 convolutions")


@pytest.fixture(scope="module")
def fast() -> GraphModel:
    try:
        return load_centernet(variant="fast")
    except UserError as exc:
        pytest.fail(str(exc))


@pytest.fixture(scope="module")
def bf16() -> GraphModel:
    if not bf16_convolutions():
        pytest.skip("this CPU cannot run bfloat16 convolutions")
    try:
        return load_centernet(variant="bf16")
    except UserError as exc:
        pytest.fail(str(exc))


@pytest.mark.parametrize("name", ["render_a", "render_b", "noise", "gradient"])
def test_fast_matches_tfjs(fast: GraphModel, fixtures: dict, name: str) -> None:
    err = fixture_errors(fast, fixtures[name])
    assert err["classes"] == 0, err
    assert err["scores"] < TOL and err["boxes"] < TOL and err["keypoints"] < TOL, err
    assert err["wh"] < WH_TOL, err


@pytest.mark.parametrize("name", ["render_a", "render_b", "render_small"])
def test_bf16_detections_match_tfjs_within_its_tolerance(bf16: GraphModel, fixtures: dict, name: str) -> None:
    """Order-free: each TF.js detection >= 0.25 has a same-class row with a near box and score."""
    from stages.detect.centernet_model import centernet_raw

    rows, ref = centernet_raw(bf16, fixtures[name].rgb), fixtures[name].ref["detections"]
    strong = ref[ref[:, 4] >= 0.25]
    assert len(strong) > 0
    for r in strong:
        same = rows[rows[:, 5] == r[5]]
        assert len(same), (name, r)
        d = np.abs(same[:, :4] - r[:4]).max(axis=1)
        i = int(np.argmin(d))
        assert d[i] < BF16_BOX_TOL and abs(same[i, 4] - r[4]) < BF16_SCORE_TOL, (name, r, same[i])


def test_bf16_heads_are_float32(bf16: GraphModel, fixtures: dict) -> None:
    got = bf16.run({"tower_0/images": np.zeros((1, 512, 512, 3), np.float32)}, [DETECTIONS, KEYPOINTS, WH])
    assert all(v.dtype == np.float32 for v in got.values())
    err = fixture_errors(bf16, fixtures["render_a"])
    assert err["keypoints"] < BF16_SCORE_TOL, err


def test_runner_presets_pick_the_variant_and_input() -> None:
    det = CenterNetDetector(runner="fast-384")
    assert (det.model.variant, det.size) == ("fast", 384) and RUNNERS["bf16-384"] == ("bf16", 384)
    assert CenterNetDetector().model.variant == "reference"
    with pytest.raises(UserError, match=r"runner must be one of .*auto-320, auto-512, not 'int4'"):
        CenterNetDetector(runner="int4")


@pytest.mark.parametrize(("auto", "native", "convs", "expected"), [
    ("auto-320", True, True, "bf16-320"), ("auto-320", False, True, "fast-320"), ("auto-320", False, False, "fast-320"),
    ("auto-512", True, True, "bf16"), ("auto-512", False, True, "fast"), ("auto-512", False, False, "fast")])
def test_auto_runner_takes_bf16_only_where_the_cpu_has_it_natively(monkeypatch: pytest.MonkeyPatch, auto: str,
                                                                   native: bool, convs: bool, expected: str) -> None:
    monkeypatch.setattr(centernet, "native_bf16", lambda: native)
    monkeypatch.setattr(centernet, "bf16_convolutions", lambda: convs)
    assert resolve_runner(auto) == expected
    assert resolve_runner("fast") == "fast"


def test_a_bf16_runner_without_bf16_convolutions_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(centernet, "bf16_convolutions", lambda: False)
    with pytest.raises(UserError, match=r"runner 'bf16-320' needs bfloat16 convolutions .* use 'auto-320'") as exc:
        resolve_runner("bf16-320")
    assert "\n" not in str(exc.value)


# ---------------------------------------------------------------- the rewrites on a synthetic block


def _b64(s: str) -> str:
    return base64.b64encode(s.encode()).decode()


def _attr(stride: int = 1, acts: tuple[str, ...] = ()) -> dict:
    a = {"strides": {"list": {"i": ["1", str(stride), str(stride), "1"]}}, "padding": {"s": _b64("SAME")},
         "data_format": {"s": _b64("NHWC")}}
    if acts:
        a |= {"fused_ops": {"list": {"s": [_b64(s) for s in ("BiasAdd", *acts)]}}, "num_args": {"i": "1"}}
    return a


def _node(name: str, op: str, inputs: list[str], attr: dict | None = None) -> dict:
    return {"name": name, "op": op, "input": inputs, "attr": attr or {}}


def _block(variant: str) -> GraphModel:
    """expand 1x1 -> hard-swish -> depthwise 3x3 (Relu) -> project 1x1 -> + input -> Relu -> 1x1 head (Sigmoid)."""
    rng = np.random.default_rng(7)
    consts = {"we": rng.normal(size=(1, 1, 4, 8)), "be": rng.normal(size=8), "c": np.array(0.1666259765625),
              "three": np.array(3.0), "wd": rng.normal(size=(3, 3, 8, 1)), "bd": rng.normal(size=8),
              "wp": rng.normal(size=(1, 1, 8, 4)) * 0.3, "bp": rng.normal(size=4),
              "wh": rng.normal(size=(1, 1, 4, 3)), "bh": rng.normal(size=3)}
    consts = {k: np.asarray(v, np.float32) for k, v in consts.items()}
    nodes = [_node(k, "Const", [], {"dtype": {"type": "DT_FLOAT"}}) for k in consts]
    nodes += [_node("x", "Placeholder", [], {"dtype": {"type": "DT_FLOAT"},
                                             "shape": {"shape": {"dim": [{"size": s} for s in ("1", "9", "9", "4")]}}}),
              _node("e", "_FusedConv2D", ["x", "we", "be"], _attr(acts=())),
              _node("hs/mul", "Mul", ["c", "e"]), _node("hs/add", "Add", ["e", "three"]),
              _node("hs/relu6", "Relu6", ["hs/add"]), _node("hs", "Mul", ["hs/mul", "hs/relu6"]),
              _node("d", "FusedDepthwiseConv2dNative", ["hs", "wd", "bd"], _attr(acts=("Relu",))),
              _node("p", "_FusedConv2D", ["d", "wp", "bp"], _attr(acts=())),
              _node("res", "AddV2", ["p", "x"]), _node("r", "Relu", ["res"]),
              _node("h", "_FusedConv2D", ["r", "wh", "bh"], _attr(acts=())), _node("out", "Sigmoid", ["h"])]
    weights = [{"name": k, "shape": list(v.shape), "dtype": "float32"} for k, v in consts.items()]
    spec = {"format": "graph-model", "modelTopology": {"node": nodes},
            "weightsManifest": [{"paths": ["w.bin"], "weights": weights}]}
    data = b"".join(v.astype("<f4").tobytes() for v in consts.values())
    return GraphModel.from_spec(spec, data, "block.json", variant)


def test_rewrites_keep_the_block_exact_in_float32() -> None:
    x = np.random.default_rng(8).normal(size=(1, 9, 9, 4)).astype(np.float32) * 2
    ref = _block("reference").run({"x": x}, ["out", "r"])
    fast = _block("fast")
    got = fast.run({"x": x}, ["out", "r"])
    # the project conv runs inside the residual add; float32 keeps TF's hard-swish ops (in three passes)
    assert {"p", "hs/mul", "hs/add", "hs/relu6"} <= fast._fused and "e" not in fast._fused
    np.testing.assert_allclose(got["r"], ref["r"], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(got["out"], ref["out"], rtol=1e-5, atol=1e-6)


@needs_bf16
def test_rewrites_keep_the_block_close_in_bfloat16() -> None:
    x = np.random.default_rng(8).normal(size=(1, 9, 9, 4)).astype(np.float32) * 2
    ref = _block("reference").run({"x": x}, ["out", "r"])
    bf16 = _block("bf16")
    assert {"e", "p"} <= bf16._fused  # bfloat16: the expand conv also runs inside the hard-swish
    low = bf16.run({"x": x}, ["out", "r"])
    assert low["out"].dtype == np.float32
    np.testing.assert_allclose(low["r"], ref["r"], rtol=0.05, atol=0.1)
    np.testing.assert_allclose(low["out"], ref["out"], atol=0.05)


def test_a_fused_node_cannot_be_fetched_and_a_bad_variant_is_named() -> None:
    x = np.zeros((1, 9, 9, 4), np.float32)
    with pytest.raises(UserError, match="node p is fused"):
        _block("fast").run({"x": x}, ["p"])
    assert _block("reference").run({"x": x}, ["p"])["p"].shape == (1, 9, 9, 4)
    with pytest.raises(UserError, match="runner variant must be one of reference, fast, bf16, not 'int8'"):
        _block("int8")


def test_the_stage_param_offers_every_preset() -> None:
    from typing import get_args

    from stages.detect.configs import CenterNetConfig
    from stages.detect.stage import DetectParams

    assert set(get_args(CenterNetConfig.model_fields["runner"].annotation)) == set(RUNNER_NAMES)
    assert DetectParams(backend={"name": "centernet", "runner": "bf16-384"}).backend.runner == "bf16-384"
    with pytest.raises(ValueError, match="runner"):
        DetectParams(backend={"name": "centernet", "runner": "int8"})


@pytest.mark.parametrize("kind", ["ties", "normal", "sparse", "negative"])
def test_fast_top_k_equals_the_reference_top_k(kind: str) -> None:
    from stages.detect.tfjs.kernels import top_k, top_k_fast

    g = torch.Generator().manual_seed(3)
    for n, k in ((1, 1), (50, 7), (3000, 100), (200_000, 100), (200_000, 0)):
        if kind == "ties":
            x = torch.randint(0, 20, (2, n), generator=g).float()
        elif kind == "normal":
            x = torch.randn(2, n, generator=g)
        elif kind == "sparse":  # CenterNet's peak map: mostly zeros, sampled thresholds land on 0
            x = torch.where(torch.rand(2, n, generator=g) < 0.01, torch.rand(2, n, generator=g), 0.0)
        else:
            x = -torch.rand(2, n, generator=g).round(decimals=2)
        want, got = top_k(x, k), top_k_fast(x, k)
        assert torch.equal(want[0], got[0]) and torch.equal(want[1], got[1]), (kind, n, k)
