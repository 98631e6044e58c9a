"""Message specs: limits, and any spec within limits round-trips exactly through a cell."""

from __future__ import annotations

import mmap

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from shm import ArraySpec, MessageError, MessageSpec, SpecError
from shm.cell import CellAccess
from shm.layout import CellLayout

DTYPES = ["bool", "uint8", "int8", "uint16", "int16", "uint32", "int32", "uint64", "int64",
          "float16", "float32", "float64"]


class FakeSegment:
    """Just enough of a Segment for CellAccess: an anonymous mapping, a header page, two cells."""

    def __init__(self, spec: MessageSpec):
        self.spec = spec
        self.layout = CellLayout.of(spec)
        self.cells = 2
        self.mm = mmap.mmap(-1, 4096 + self.layout.size * 2)

    def cell_base(self, i: int) -> int:
        return 4096 + i * self.layout.size

    def wake(self, waiters: int) -> None:
        assert waiters == 0


array_specs = st.builds(
    ArraySpec,
    name=st.from_regex(r"[a-z_][a-z0-9_]{0,31}", fullmatch=True),
    dtype=st.sampled_from(DTYPES),
    shape=st.lists(st.integers(1, 9), min_size=0, max_size=4).map(tuple),
)
specs = st.builds(
    MessageSpec,
    arrays=st.lists(array_specs, max_size=6, unique_by=lambda a: a.name).map(tuple),
    meta_max=st.integers(64, 4096),
)
meta_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**63 - 1) | st.floats(allow_nan=False)
    | st.text(max_size=20) | st.binary(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=10,
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(spec=specs, data=st.data())
def test_any_spec_round_trips_exactly(spec: MessageSpec, data: st.DataObject) -> None:
    assert MessageSpec.from_dict(spec.to_dict()) == spec
    arrays = {a.name: data.draw(hnp.arrays(np.dtype(a.dtype), a.shape)) for a in spec.arrays}
    meta = data.draw(meta_values)
    layout = CellLayout.of(spec)
    try:
        blob = layout.pack_meta(meta, "c")
    except MessageError:
        assume(False)  # over the declared maximum: refused, tested below
    cells = CellAccess(FakeSegment(spec))
    lock = cells.begin(1)
    for name, src in layout.check_arrays(arrays, "c").items():
        np.copyto(cells.rw_views(1)[name], src)
    cells.commit(1, lock, 5, 123, 2.5, -7, blob)
    msg = cells.read(1)
    assert msg is not None
    assert (msg.seq, msg.write_ns, msg.sim_time, msg.frame_id) == (5, 123, 2.5, -7)
    assert msg.meta == meta
    for name, want in arrays.items():
        got = msg.arrays[name]
        assert got.dtype == want.dtype and got.shape == want.shape
        assert got.tobytes() == want.tobytes()  # bit-exact, NaNs included


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"name": "9bad", "dtype": "uint8", "shape": (1,)}, "array name"),
        ({"name": "a", "dtype": "complex64", "shape": (1,)}, "not supported"),
        ({"name": "a", "dtype": "nosuch", "shape": (1,)}, "unknown dtype"),
        ({"name": "a", "dtype": "uint8", "shape": (0,)}, "shape"),
        ({"name": "a", "dtype": "uint8", "shape": (1,) * 7}, "shape"),
    ],
)
def test_bad_array_spec_is_refused(kwargs: dict, needle: str) -> None:
    with pytest.raises(SpecError, match=needle):
        ArraySpec(**kwargs)


def test_bad_message_spec_is_refused() -> None:
    a = ArraySpec("a", "uint8", (2,))
    with pytest.raises(SpecError, match="not unique"):
        MessageSpec((a, a))
    with pytest.raises(SpecError, match="meta_max"):
        MessageSpec((a,), meta_max=-1)


def test_message_checks_name_the_field() -> None:
    layout = CellLayout.of(MessageSpec((ArraySpec("rgb", "uint8", (2, 2, 3)),), meta_max=16))
    with pytest.raises(MessageError, match="'rgb' is <f4"):
        layout.check_arrays({"rgb": np.zeros((2, 2, 3), np.float32)}, "cam")
    with pytest.raises(MessageError, match=r"expected \|u1\[2, 2, 3\]"):
        layout.check_arrays({"rgb": np.zeros((2, 2), np.uint8)}, "cam")
    with pytest.raises(MessageError, match="missing"):
        layout.check_arrays({}, "cam")
    with pytest.raises(MessageError, match="over the declared maximum of 16"):
        layout.pack_meta({"x": "y" * 40}, "cam")
    with pytest.raises(MessageError, match="msgpack"):
        layout.pack_meta({"x": object()}, "cam")


def test_arrays_are_64_byte_aligned() -> None:
    spec = MessageSpec((ArraySpec("a", "uint8", (3,)), ArraySpec("b", "float64", (5,))), meta_max=10)
    layout = CellLayout.of(spec)
    assert all(off % 64 == 0 for off in layout.array_offsets)
    assert layout.size % 4096 == 0
