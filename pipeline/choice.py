"""Implementations chosen by name: a param whose value is one of several config classes, each with
`name: Literal[...]` (a pydantic discriminated union, as LeRobot chooses its policies).

    backend: Choice(LocalConfig, OpenAIConfig, OracleConfig) = Field(default_factory=LocalConfig)

In a graph file `backend: {name: oracle, median_ms: 800}`; `backend: oracle` is short for
`{name: oracle}`, and a mapping without a name is the first (the default) config's, so
`--set stages.vlm.params.backend.model_path=F` works on a graph that never named its backend.
"""

from __future__ import annotations

from typing import Annotated, Any, Union

from pydantic import BaseModel, BeforeValidator, Field


def name_of(config: type[BaseModel]) -> str | None:
    """The name a config class answers to (None: not one of a choice)."""
    field = config.model_fields.get("name")
    return field.default if field is not None else None


def Choice(*configs: type[BaseModel]) -> Any:
    """The type of a param that holds one of `configs`; the first is the default's."""
    default = name_of(configs[0])

    def shorthand(value: Any) -> Any:
        if isinstance(value, str):
            return {"name": value}
        if isinstance(value, dict) and "name" not in value:
            return {"name": default, **value}
        return value

    return Annotated[Union[configs], Field(discriminator="name"), BeforeValidator(shorthand)]  # noqa: UP007
