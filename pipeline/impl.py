"""Resolving `module:Class` stage implementations and validating their params."""

from __future__ import annotations

import importlib
from typing import Any

from pydantic import BaseModel, ValidationError

from pipeline.stage import Stage


class ImplError(ValueError):
    """An implementation path or its params are wrong; `subpath` extends the field path."""

    def __init__(self, message: str, subpath: str = ""):
        super().__init__(message)
        self.subpath = subpath


def resolve_impl(path: str) -> type[Stage]:
    module_name, sep, class_name = path.partition(":")
    if not sep or not module_name or not class_name or module_name.startswith("."):
        raise ImplError(f"expected 'package.module:Class', got {path!r}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ImplError(f"cannot import module {module_name!r} ({exc})") from None
    except Exception as exc:  # the module itself is broken: a syntax error, an error at import
        raise ImplError(f"importing module {module_name!r} failed: {type(exc).__name__}: {exc}") from None
    cls = getattr(module, class_name, None)
    if cls is None:
        raise ImplError(f"module {module_name!r} has no {class_name!r}")
    if not (isinstance(cls, type) and issubclass(cls, Stage)):
        raise ImplError(f"{path} is not a Stage class (subclass pipeline.stage.Stage)")
    return cls


def validate_params(cls: type[Stage], params: dict[str, Any]) -> BaseModel:
    try:
        return cls.Params.model_validate(params)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"])
        if err["type"] == "extra_forbidden":
            accepted = ", ".join(cls.Params.model_fields) or "none"
            raise ImplError(f"unknown parameter of {cls.__name__} (accepted: {accepted})", loc) from None
        raise ImplError(err["msg"], loc) from None
