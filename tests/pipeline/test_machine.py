"""The CPU line in provenance: the model and its widest vector extension, read from /proc/cpuinfo."""

from __future__ import annotations

import pytest

from pipeline import machine

CPUINFO = "processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse2 {flags}\n"


@pytest.mark.parametrize(("flags", "want"), [
    ("avx2 avx512f avx512_bf16 amx_bf16", "AMD EPYC (AMX)"),
    ("avx2 avx512f avx512_bf16", "AMD EPYC (AVX512-BF16)"),
    ("avx2 avx512f", "AMD EPYC (AVX-512)"),
    ("avx2", "AMD EPYC (AVX2)"),
    ("", "AMD EPYC"),
])
def test_cpu_line_names_the_widest_extension(monkeypatch: pytest.MonkeyPatch, flags: str, want: str) -> None:
    monkeypatch.setattr(machine, "_cpuinfo", lambda: CPUINFO.format(flags=flags).splitlines())
    assert machine.cpu_line() == want


def test_no_cpuinfo_falls_back_to_the_platform(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(machine, "_cpuinfo", lambda: [])
    assert machine.cpu_extension() is None and machine.cpu_line()
