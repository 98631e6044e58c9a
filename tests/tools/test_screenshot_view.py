"""tools.screenshot_view's pure parts (the browser itself is a development tool, not installed by `make`)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tools.screenshot_view import main, part_end


def test_the_last_split_part_is_found_by_the_end_of_its_span() -> None:
    names = ["v_33_333333ms__6_836666666s.rrd", "v_61_26333333s__68_066666668s.rrd", "v_6_836666666s__13_64s.rrd"]
    assert [round(part_end(Path(n)), 3) for n in names] == [6.837, 68.067, 13.64]
    assert max(names, key=lambda n: part_end(Path(n))) == names[1]


def test_a_missing_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path / "out.png"), str(tmp_path / "none.rrd")]) == 2
    assert capsys.readouterr().err == f"error: {tmp_path / 'none.rrd'}: no such file\n"
