"""What CPU a figure was measured on, for provenance: the model name and its widest vector
extension, since machines sold under one name differ where it matters here (CenterNet's `auto-512`
is `bf16` with native bf16, `fast` without: docs/perception.md, runner variants)."""

from __future__ import annotations

import platform
from pathlib import Path

# /proc/cpuinfo flag -> name, widest first
EXTENSIONS = (("amx_bf16", "AMX"), ("avx512_bf16", "AVX512-BF16"), ("avx512f", "AVX-512"), ("avx2", "AVX2"))


def _cpuinfo() -> list[str]:
    try:
        return Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return []


def cpu_model() -> str:
    for line in _cpuinfo():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def cpu_extension() -> str | None:
    """The widest of EXTENSIONS the CPU has, or None (not x86, or no /proc/cpuinfo)."""
    flags = next((set(line.split(":", 1)[1].split()) for line in _cpuinfo() if line.startswith("flags")), set())
    return next((name for flag, name in EXTENSIONS if flag in flags), None)


def cpu_line() -> str:
    """`AMD EPYC (AVX512-BF16)`: the model with its widest vector extension where known."""
    ext = cpu_extension()
    return f"{cpu_model()} ({ext})" if ext else cpu_model()
