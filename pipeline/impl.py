"""Resolving `module:Class` stage implementations and validating their params."""

from __future__ import annotations

import importlib
import types
from typing import Annotated, Any, Union, get_args, get_origin

from pydantic import BaseModel, ValidationError

from pipeline.choice import name_of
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


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models a field may hold (one, or the members of a union)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    if get_origin(annotation) is Annotated:
        return _models_in(get_args(annotation)[0])
    if get_origin(annotation) in (Union, types.UnionType):
        return [m for a in get_args(annotation) for m in _models_in(a)]
    return []


def error_path(model: type[BaseModel], loc: tuple[Any, ...]) -> tuple[str, type[BaseModel] | None]:
    """A validation error's location as the graph file's path (a union's tag, which pydantic puts in
    the location, dropped), and the model that owns its last key."""
    path: list[str] = []
    owner: type[BaseModel] | None = model
    cur: type[BaseModel] | None = model
    parts = list(loc)
    i = 0
    while i < len(parts):
        part = parts[i]
        path.append(str(part))
        i += 1
        owner = cur
        field = cur.model_fields.get(part) if cur is not None and isinstance(part, str) else None
        members = _models_in(field.annotation) if field is not None else []
        if len(members) > 1 and i < len(parts) and any(name_of(m) == parts[i] for m in members):
            cur = next(m for m in members if name_of(m) == parts[i])
            i += 1
        else:
            cur = members[0] if len(members) == 1 else None
    return ".".join(path), owner


def validate_params(cls: type[Stage], params: dict[str, Any]) -> BaseModel:
    try:
        return cls.Params.model_validate(params)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc, owner = error_path(cls.Params, tuple(err["loc"]))
        if err["type"] == "extra_forbidden":
            accepted = ", ".join(owner.model_fields) if owner is not None else ""
            where = cls.__name__ if owner is cls.Params else (owner.__name__ if owner is not None else cls.__name__)
            raise ImplError(f"unknown parameter of {where} (accepted: {accepted or 'none'})", loc) from None
        raise ImplError(err["msg"], loc) from None
