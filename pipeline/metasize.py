"""The worst-case msgpack size of a meta schema: what a channel's `meta_max` must hold.

A message's meta goes out as `msgpack.packb(model.model_dump(mode="json"))` (every field, defaults
included), so its size is bounded when every field is: a bool, an int, a float, None, a `Literal`
or an enum; a str, list, tuple, set or dict with `max_length`; a fixed tuple; a nested model; a
union of those. Anything else (a str or list without `max_length`, `Any`, a model taking extra
keys) makes the schema unbounded: `worst_case_bytes` returns None.

Sizes are msgpack's: an int the most its bounds (`ge`/`le`/`gt`/`lt`) need (9 bytes unbounded), a
float 9 (a double), a str 4 bytes per character (UTF-8's worst) plus its header, a container its
header plus its worst items.
"""

from __future__ import annotations

import enum
import math
import types
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import msgpack
from pydantic import BaseModel
from pydantic.fields import FieldInfo

UTF8_MAX = 4  # bytes of one character at most


def _items_header(n: int) -> int:
    """Bytes of an array's or a map's header for `n` items."""
    if n <= 15:
        return 1
    return 3 if n <= 0xFFFF else 5


def _str_header(n: int) -> int:
    if n <= 31:
        return 1
    if n <= 0xFF:
        return 2
    return 3 if n <= 0xFFFF else 5


def _int_bytes(v: int) -> int:
    return len(msgpack.packb(max(min(v, 2**64 - 1), -(2**63))))


def _bounds(meta: list[Any]) -> dict[str, Any]:
    """A field's constraints by name (ge, gt, le, lt, max_length), from pydantic's metadata objects."""
    out: dict[str, Any] = {}
    for m in meta:
        if isinstance(m, FieldInfo):  # Annotated[int, Field(ge=0)] inside a container
            out.update(_bounds(list(m.metadata)))
            continue
        for key in ("ge", "gt", "le", "lt", "max_length"):
            if getattr(m, key, None) is not None:
                out[key] = getattr(m, key)
    return out


def _value(v: Any) -> int | None:
    try:
        return len(msgpack.packb(v.value if isinstance(v, enum.Enum) else v, use_bin_type=True))
    except (TypeError, ValueError):
        return None


def _worst(tp: Any, meta: list[Any]) -> int | None:
    origin = get_origin(tp)
    if origin is Annotated:
        inner, *extra = get_args(tp)
        return _worst(inner, [*meta, *extra])
    bounds = _bounds(meta)
    length = bounds.get("max_length")
    if tp is type(None) or tp is None:
        return 1
    if tp is bool:
        return 1
    if tp is int:
        lo = math.ceil(bounds["ge"]) if "ge" in bounds else math.floor(bounds["gt"]) + 1 if "gt" in bounds else None
        hi = math.floor(bounds["le"]) if "le" in bounds else math.ceil(bounds["lt"]) - 1 if "lt" in bounds else None
        if lo is None or hi is None:
            return 9
        return max(_int_bytes(lo), _int_bytes(hi))
    if tp is float:
        return 9
    if tp is str:
        return None if length is None else _str_header(UTF8_MAX * length) + UTF8_MAX * length
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        sizes = [_value(v) for v in tp]
        return None if not sizes or None in sizes else max(sizes)  # type: ignore[type-var]
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return worst_case_bytes(tp)
    args = get_args(tp)
    if origin is Literal:
        sizes = [_value(v) for v in args]
        return None if None in sizes else max(sizes)  # type: ignore[type-var]
    if origin in (Union, types.UnionType):
        sizes = [_worst(a, []) for a in args]
        return None if None in sizes else max(sizes)  # type: ignore[type-var]
    if origin is tuple and args and args[-1] is not Ellipsis:  # a fixed tuple: one item per position
        sizes = [_worst(a, []) for a in args]
        return None if None in sizes else _items_header(len(args)) + sum(sizes)  # type: ignore[arg-type]
    if origin in (list, tuple, set, frozenset) and args:
        item = _worst(args[0], [])
        return None if item is None or length is None else _items_header(length) + length * item
    if origin is dict and len(args) == 2:
        k, v = _worst(args[0], []), _worst(args[1], [])
        return None if k is None or v is None or length is None else _items_header(length) + length * (k + v)
    return None


def worst_case_bytes(model: type[BaseModel]) -> int | None:
    """The most bytes `msgpack.packb(m.model_dump(mode="json"))` can take for an instance `m`, or
    None if the schema does not bound it."""
    if model.model_config.get("extra") == "allow":
        return None
    total = _items_header(len(model.model_fields))
    for name, field in model.model_fields.items():
        size = _worst(field.annotation, list(field.metadata))
        if size is None:
            return None
        key = len(name.encode())
        total += _str_header(key) + key + size
    return total
