"""What this CPU can do in bfloat16, for choosing a CenterNet runner.

Three kinds of 2-vCPU machine have run this project, and bf16 means something different on each:
- AMX or AVX512-BF16 (native bf16): oneDNN's bf16 convolutions are the fastest runner (docs/perception.md);
- AVX-512 without native bf16: they run, emulated, slower than float32 at the same size;
- AVX2 only: oneDNN refuses them ("bf16 path needs the cpu support avx_ne_convert or avx512bw,
  avx512vl and avx512dq").
torch's CPU probes are private; each is read defensively, and a probe that is missing reads False.
"""

from __future__ import annotations

import torch


def _probe(fn_name: str) -> bool:
    fn = getattr(torch.cpu, fn_name, None)
    try:
        return bool(fn()) if fn is not None else False
    except RuntimeError:
        return False


def bf16_convolutions() -> bool:
    """oneDNN can run bfloat16 convolutions here at all (natively or emulated)."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def native_bf16() -> bool:
    """bfloat16 arithmetic in hardware (AMX tiles or AVX512-BF16): where bf16 beats float32."""
    return bf16_convolutions() and (_probe("_is_amx_tile_supported") or _probe("_is_avx512_bf16_supported"))
