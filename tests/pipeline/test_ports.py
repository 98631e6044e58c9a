"""Ports: a stage's declared reads and writes checked against channels, one case per line."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from pipeline.ports import Array, Port, PortError, check_ports
from pipeline.stage import Stage
from shm import ArraySpec, MessageSpec


class Camera(Stage):
    writes = {"image": Port(arrays={"rgb": Array("uint8", ("H", "W", 3)), "depth": Array("float32", ("H", "W")),
                                    "ids": Array("int32", ("H", "W"), optional="masks"),
                                    "kinds": Array("int32", ("H", "W"), optional="masks")})}


class Consumer(Stage):
    reads = {"image": Port(arrays={"depth": Array("float32", ("H", "W"))}),
             "events": Port(kind="ring", required=False)}
    writes = {"boxes": Port(arrays={"boxes": Array("float32", ("K", 4)), "mask": Array("bool", ("K", "H", "W"))})}


def spec(**arrays: tuple[str, tuple[int, ...]]) -> MessageSpec:
    return MessageSpec(tuple(ArraySpec(n, d, s) for n, (d, s) in arrays.items()))


IMAGE = spec(rgb=("uint8", (4, 6, 3)), depth=("float32", (4, 6)))
BOXES = spec(boxes=("float32", (8, 4)), mask=("bool", (8, 4, 6)))


def consumer(image: MessageSpec = IMAGE, boxes: MessageSpec = BOXES, events: str | None = None,
             kind: str = "slot", extra_reads: dict[str, str] | None = None) -> dict[str, int]:
    channels: dict[str, Any] = {"img": (kind, image), "out": ("slot", boxes), "ev": ("slot", MessageSpec())}
    reads = {"image": "img", **({"events": events} if events else {}), **(extra_reads or {})}
    return check_ports(Consumer, Consumer.ports(None), reads, {"boxes": "out"}, channels, {})


def camera(image: MessageSpec, dims: dict[str, int] | None = None) -> dict[str, int]:
    return check_ports(Camera, Camera.ports(None), {}, {"image": "img"}, {"img": ("slot", image)}, dims or {})


CASES: list[tuple[str, Callable[[], Any], str]] = [
    ("symbol disagrees", lambda: consumer(boxes=spec(boxes=("float32", (8, 4)), mask=("bool", (8, 5, 6)))),
     "writes.boxes: channel 'out' array mask is bool[8, 5, 6], expected bool[K, H, W]: does not match "
     "(H=4 from reads.image depth)"),
    ("wrong dtype", lambda: consumer(image=spec(depth=("float64", (4, 6)))),
     "reads.image: channel 'img' array depth is float64[4, 6], expected float32[H, W]"),
    ("missing array", lambda: consumer(image=spec(rgb=("uint8", (4, 6, 3)))),
     "reads.image: channel 'img' lacks array depth: float32[H, W]"),
    ("wrong rank", lambda: consumer(image=spec(depth=("float32", (4, 6, 1)))), "has 3 dimensions, expected 2"),
    ("kind", lambda: consumer(kind="ring"), "reads.image: channel 'img' is a ring, the port needs a slot"),
    ("optional port kind", lambda: consumer(events="ev"), "reads.events: channel 'ev' is a slot, the port needs a ring"),
    ("unknown port", lambda: consumer(extra_reads={"nope": "img"}), "reads.nope: Consumer has no port 'nope'"),
    ("writer extra array", lambda: consumer(boxes=spec(boxes=("float32", (8, 4)), mask=("bool", (8, 4, 6)),
                                                       more=("uint8", (1,)))),
     "writes.boxes: channel 'out' holds arrays the port does not write: more"),
    ("half a group", lambda: camera(spec(rgb=("uint8", (4, 6, 3)), depth=("float32", (4, 6)), ids=("int32", (4, 6)))),
     "channel 'img' must hold all of ids, kinds (masks) or none of them"),
    ("bound from params", lambda: camera(IMAGE, {"W": 8}), "expected uint8[H, W, 3]: does not match (W=8 from params)"),
]


@pytest.mark.parametrize(("label", "check", "expected"), CASES, ids=[c[0] for c in CASES])
def test_a_channel_that_does_not_fit_its_port_is_named(label: str, check: Callable[[], Any], expected: str) -> None:
    with pytest.raises(PortError) as info:
        check()
    assert expected in f"{info.value.path}: {info.value}"


def test_fitting_channels_bind_the_symbols() -> None:
    assert consumer() == {"H": 4, "W": 6, "K": 8}  # extra arrays on a read channel are fine (rgb)
    both = spec(rgb=("uint8", (4, 6, 3)), depth=("float32", (4, 6)), ids=("int32", (4, 6)), kinds=("int32", (4, 6)))
    assert camera(both, {"H": 4, "W": 6}) == {"H": 4, "W": 6}
    assert camera(IMAGE) == {"H": 4, "W": 6}  # the optional group left out


def test_port_variants() -> None:
    port = Camera.writes["image"]
    assert set(port.only("rgb").arrays) == {"rgb"}
    assert port.requiring("masks").arrays["ids"].optional is None and not port.optional().required
