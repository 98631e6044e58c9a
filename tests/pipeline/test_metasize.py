"""The worst-case msgpack size of a meta schema, on a table of small schemas: each bounded one is
checked against its largest instance, packed the way the runner packs a meta."""

from __future__ import annotations

import enum
from typing import Annotated, Any, Literal

import msgpack
import pytest
from pydantic import BaseModel, ConfigDict, Field

from pipeline.metasize import worst_case_bytes


class Flags(BaseModel):
    ok: bool
    gone: None = None


class Small(BaseModel):
    n: int = Field(ge=0, le=100)


class Wide(BaseModel):
    n: int = Field(ge=-40_000, lt=300)


class AnyInt(BaseModel):
    n: int
    x: float


class Label(BaseModel):
    name: str = Field(max_length=10)


class Long(BaseModel):
    text: str = Field(max_length=100)


class Kind(enum.Enum):
    A = "a"
    LONGER = "longer"


class Choice(BaseModel):
    kind: Literal["point", "spin"]
    k: Kind
    maybe: float | None = None


class Points(BaseModel):
    pts: list[tuple[float, float]] = Field(max_length=20)


class Names(BaseModel):
    names: list[Annotated[str, Field(max_length=4)]] = Field(max_length=3)
    counts: dict[Literal["x", "y"], int] = Field(max_length=2)


class Nested(BaseModel):
    head: Small
    labels: tuple[Label, ...] = Field(max_length=2)


class Unbounded(BaseModel):
    name: str


class OpenList(BaseModel):
    xs: list[int]


class Loose(BaseModel):
    model_config = ConfigDict(extra="allow")
    n: int = Field(ge=0, le=1)


class Anything(BaseModel):
    x: Any


# schema, its largest instance (None: unbounded), the expected worst case
TABLE: list[tuple[type[BaseModel], dict[str, Any] | None, int | None]] = [
    (Flags, {"ok": True, "gone": None}, 1 + 3 + 1 + 5 + 1),
    (Small, {"n": 100}, 1 + 2 + 1),
    (Wide, {"n": -40_000}, 1 + 2 + 5),
    (AnyInt, {"n": -(2**63), "x": 1.5}, 1 + 2 + 9 + 2 + 9),
    (Label, {"name": "\U0001F600" * 10}, 1 + 5 + 2 + 40),
    (Long, {"text": "\U0001F600" * 100}, 1 + 5 + 3 + 400),
    (Choice, {"kind": "point", "k": "longer", "maybe": 0.5}, 1 + 5 + 6 + 2 + 7 + 6 + 9),
    (Points, {"pts": [(0.5, 0.5)] * 20}, 1 + 4 + 3 + 20 * (1 + 9 + 9)),
    (Names, {"names": ["\U0001F600" * 4] * 3, "counts": {"x": -(2**63), "y": -(2**63)}},
     1 + 6 + 1 + 3 * (1 + 16) + 7 + 1 + 2 * (2 + 9)),
    (Nested, {"head": {"n": 100}, "labels": [{"name": "\U0001F600" * 10}] * 2}, 1 + 5 + 4 + 7 + 1 + 2 * 48),
    (Unbounded, None, None),
    (OpenList, None, None),
    (Loose, None, None),
    (Anything, None, None),
]


@pytest.mark.parametrize(("schema", "largest", "expected"), TABLE, ids=[t[0].__name__ for t in TABLE])
def test_worst_case_of_a_schema(schema: type[BaseModel], largest: dict[str, Any] | None, expected: int | None) -> None:
    assert worst_case_bytes(schema) == expected
    if largest is not None:  # the bound is reached: the largest instance packs to exactly that
        packed = msgpack.packb(schema.model_validate(largest).model_dump(mode="json"), use_bin_type=True)
        assert len(packed) == expected
