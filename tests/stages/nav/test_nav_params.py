"""The nav stage's executor configs at `pipeline check`: chosen by name (a bare name is short for
`{name: ...}`, no name means `velocity`); a wrong one is the graph's one-line error naming the field."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.checks import check_graph
from pipeline.errors import GraphError
from pipeline.graph import load_graph
from stages.nav.discrete import DiscreteConfig, DiscreteExecutor
from stages.nav.stage import NavParams, NavStage
from stages.nav.velocity import VelocityConfig, VelocityExecutor

GRAPH = str(Path(__file__).parents[3] / "profiles" / "rtnav.yaml")
P = "stages.nav.params.executor"


def check(*sets: str) -> NavParams:
    graph = load_graph(GRAPH, sets)
    check_graph(graph, GRAPH)
    return NavParams.model_validate(graph.stages["nav"].params)


def test_the_executor_is_chosen_by_name_velocity_by_default() -> None:
    assert check().executor == VelocityConfig()
    assert check(f"{P}=discrete").executor == DiscreteConfig()
    assert check(f"{P}.name=discrete", f"{P}.wait_for_map=true").executor == DiscreteConfig(wait_for_map=True)
    assert check(f"{P}.recover_s=0.5").executor == VelocityConfig(recover_s=0.5)  # no name: the default's
    assert check(f"{P}.escape.stuck_after=3").executor.escape.stuck_after == 3
    assert isinstance(NavStage.for_test(dims={"P": 64}).executor, VelocityExecutor)
    nav = NavStage.for_test({"executor": {"name": "discrete", "turn_deg": 45}}, dims={"P": 64})
    assert isinstance(nav.executor, DiscreteExecutor) and nav.executor.cfg.turn_deg == 45  # read, not copied
    assert nav.executor.escape.cfg is nav.executor.cfg


CASES = [
    ("unknown name", [f"{P}.name=bogus"], f"{P}: Input tag 'bogus' found using 'name' does not match any of the "
                                          "expected tags: 'velocity', 'discrete'"),
    ("bare unknown name", [f"{P}=bogus"], f"{P}: Input tag 'bogus'"),
    ("bad value", [f"{P}.name=velocity", f"{P}.lookahead_min=0"], f"{P}.lookahead_min: Input should be "
                                                                  "greater than 0"),
    ("the other's field", [f"{P}.name=discrete", f"{P}.recover_s=1"],
     f"{P}.recover_s: unknown parameter of DiscreteConfig"),
    ("a nested one", [f"{P}.escape.offsets_deg=[]"], f"{P}.escape.offsets_deg: Tuple should have at least 1"),
    ("not a name", [f"{P}=3"], f"{P}: Input should be a valid dictionary or object"),
]


@pytest.mark.parametrize(("label", "sets", "expected"), CASES, ids=[c[0] for c in CASES])
def test_a_wrong_executor_config_is_a_one_line_error_naming_the_field(label: str, sets: list[str],
                                                                       expected: str) -> None:
    with pytest.raises(GraphError) as info:
        check(*sets)
    msg = str(info.value)
    assert msg.startswith(f"{GRAPH}: ") and expected in msg and "\n" not in msg, msg
