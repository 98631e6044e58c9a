"""Param errors name the graph file's path: a union's tag (which pydantic puts in the location) is
dropped, and an unknown key lists the keys of the config that owns it."""

from __future__ import annotations

from typing import Literal

import pytest
from pydantic import BaseModel, ConfigDict, Field

from pipeline.choice import Choice
from pipeline.impl import ImplError, validate_params
from pipeline.stage import Stage, StageParams


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Fast(Strict):
    name: Literal["fast"] = "fast"
    speed: float = Field(default=1.0, gt=0)


class Careful(Strict):
    name: Literal["careful"] = "careful"
    margin: int = 2


class Inner(Strict):
    depth: int = Field(default=1, ge=0)


class Params(StageParams):
    backend: Choice(Fast, Careful) = Field(default_factory=Fast)
    inner: Inner = Inner()
    rate: float = 1.0


class Chooser(Stage):
    Params = Params


@pytest.mark.parametrize(("params", "path", "message"), [
    ({"backend": {"name": "fast", "sped": 2}}, "backend.sped", "unknown parameter of Fast (accepted: name, speed)"),
    ({"backend": {"name": "careful", "speed": 2}}, "backend.speed", "of Careful (accepted: name, margin)"),
    ({"backend": {"name": "fast", "speed": 0}}, "backend.speed", "greater than 0"),
    ({"backend": {"speed": -1}}, "backend.speed", "greater than 0"),  # no name: the first config's
    ({"backend": "slow"}, "backend", "'slow'"),
    ({"inner": {"depht": 1}}, "inner.depht", "unknown parameter of Inner (accepted: depth)"),
    ({"inner": {"depth": -1}}, "inner.depth", "greater than or equal to 0"),
    ({"rte": 1}, "rte", "unknown parameter of Chooser (accepted: backend, inner, rate)"),
])
def test_param_errors_name_the_path_in_the_file(params: dict, path: str, message: str) -> None:
    with pytest.raises(ImplError) as exc:
        validate_params(Chooser, params)
    assert exc.value.subpath == path and message in str(exc.value)


def test_a_bare_name_chooses_the_config() -> None:
    assert isinstance(validate_params(Chooser, {"backend": "careful"}).backend, Careful)
    assert validate_params(Chooser, {"backend": {"speed": 3}}).backend == Fast(speed=3)
