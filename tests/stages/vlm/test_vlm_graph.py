"""The VLM stage in a real graph: ports checked against ring and slot channels, `--set` of the backend,
and requests through shared-memory rings under the runner (LocalPipeline, sequential)."""

from __future__ import annotations

import time
from pathlib import Path

import yaml

from pipeline.checks import check_graph
from pipeline.graph import load_graph
from pipeline.local import LocalPipeline
from pipeline.stage import Out, Stage
from stages.common import messages as m

ANSWERS: list[m.VlmAnswerMeta] = []


class Asker(Stage):
    """Two verify requests (a near and a far point) on its first step, nothing after."""

    writes = {"requests": m.VLM_REQUESTS}

    def setup(self, ctx) -> None:
        self.n = 0

    def step(self, inputs):
        self.n += 1
        if self.n > 2:
            return None
        pt = (3.0, 4.0) if self.n == 1 else (0.0, 0.0)
        return {"requests": Out({}, m.VlmRequestMeta(id=self.n, kind="verify", index=0, target="bed",
                                                     candidates=["a bed"], points=[pt],
                                                     deadline_ns=time.monotonic_ns() + 10**10))}


class Truth(Stage):
    writes = {"truth": m.TRUTH}

    def step(self, inputs):
        return {"truth": Out({}, m.TruthMeta(index=0, episode="0", category="bed", objects=[(3.0, 4.0)],
                                             radius_m=1.0))}


class Listener(Stage):
    reads = {"answers": m.VLM_ANSWERS}

    def step(self, inputs):
        ANSWERS.extend(r.meta for r in inputs["answers"])


def graph(tmp_path: Path) -> Path:
    here = "tests.stages.vlm.test_vlm_graph"
    doc = {"clock": "real",
           "channels": {"vlm_requests": {"kind": "ring", "depth": 16, "policy": "overwrite", "meta_max": 4096},
                        "vlm_answers": {"kind": "ring", "depth": 16, "policy": "overwrite", "meta_max": 2048},
                        "truth": {"kind": "slot", "meta_max": 1024}},
           "stages": {"truth": {"impl": f"{here}:Truth", "rate_hz": 20, "budget_ms": 5, "writes": ["truth"]},
                      "asker": {"impl": f"{here}:Asker", "rate_hz": 20, "budget_ms": 5},
                      "vlm": {"impl": "stages.vlm.stage:VlmStage", "rate_hz": 20, "budget_ms": 10,
                              "reads": {"requests": "vlm_requests", "truth": "truth"},
                              "writes": {"answers": "vlm_answers"},
                              "params": {"backend": {"name": "local"}}},
                      "listener": {"impl": f"{here}:Listener", "rate_hz": 20, "budget_ms": 5,
                                   "reads": {"answers": "vlm_answers"}}}}
    doc["stages"]["asker"]["writes"] = {"requests": "vlm_requests"}
    path = tmp_path / "g.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_the_stage_in_a_graph_through_rings(tmp_path: Path, run_id: str) -> None:
    path = graph(tmp_path)
    g = load_graph(path, ["stages.vlm.params.backend.name=oracle", "stages.vlm.params.backend.median_ms=0",
                          "stages.vlm.params.backend.verify_accuracy=1"])
    check_graph(g, str(path))
    ANSWERS.clear()
    with LocalPipeline(g, run=run_id, run_dir=tmp_path) as p:
        p.step_all(rounds=5)
    assert sorted((a.id, a.p_yes > 0.5) for a in ANSWERS) == [(1, True), (2, False)]
    assert all(a.backend == "oracle" and a.error is None for a in ANSWERS)


def test_the_shipped_graphs_set_the_backend_as_a_mapping() -> None:
    root = Path(__file__).parents[3] / "profiles"
    g = load_graph(root / "rtnav-oracle.yaml", ["stages.vlm.params.backend.median_ms=0"])
    assert g.stages["vlm"].params["backend"] == {"name": "oracle", "median_ms": 0}
    g = load_graph(root / "rtnav.yaml", ["stages.vlm.params.backend=oracle"])  # the shorthand replaces it
    assert g.stages["vlm"].params["backend"] == "oracle"
