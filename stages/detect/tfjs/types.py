"""Shared pieces of the TF.js runner: value and op types, graph nodes, AttrValue decoding."""

from __future__ import annotations

import base64
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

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
