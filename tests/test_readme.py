"""The README's minimal stage works as printed: its unit test passes and its graph entry runs."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.graph import merge, parse_graph
from pipeline.local import LocalPipeline
from tests.pipeline.graphs import toy_chain

README = Path(__file__).parents[1] / "README.md"


def section_blocks() -> tuple[str, str]:
    text = README.read_text().split("### Writing a stage", 1)[1].split("\n## ", 1)[0]
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    graph = re.search(r"```yaml\n(.*?)```", text, re.S).group(1)
    return code, graph


def test_the_minimal_stage_of_the_readme(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, run_id: str) -> None:
    code, graph = section_blocks()
    assert len(code.splitlines()) + len(graph.splitlines()) < 30  # what the README promises
    (tmp_path / "mystages.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module("mystages")
    module.test_brightness()  # its own unit test
    camera = toy_chain()
    doc = merge({"channels": {"frames": camera["channels"]["frames"]},
                 "stages": {"camera": camera["stages"]["camera"]}}, yaml.safe_load(graph))
    with LocalPipeline(parse_graph(doc, "README.md"), run_id) as p:
        p.step_all(rounds=2)
        frame = p.channels["frames"].read().arrays["rgb"]
        level = p.channels["level"].read().arrays["level"][0]
    assert level == pytest.approx(2.0 * frame.mean())
    assert np.isfinite(level)
