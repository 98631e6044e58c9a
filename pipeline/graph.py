"""Graph files (contract): the typed schema, loading, and the one-line errors that name the field.

    clock: real | sync
    channels:
      frames: {kind: slot, cells: 3, meta_max: 4096, arrays: {rgb: {dtype: uint8, shape: [240, 320, 3]}}}
      events: {kind: ring, depth: 16, policy: overwrite, arrays: {}}
    stages:
      camera: {impl: stages.toy:FrameSource, rate_hz: 30, budget_ms: 10, writes: [frames]}
      relay:  {impl: stages.toy:PassThrough, trigger: frames, budget_ms: 5, reads: [frames], writes: [out]}
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from pipeline.errors import GraphError
from shm import ArraySpec, MessageSpec, SpecError

NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,47}$")
IMPL = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ArrayDecl(Strict):
    dtype: str
    shape: list[int] = Field(default_factory=list)


class ChannelDecl(Strict):
    kind: Literal["slot", "ring"]
    arrays: dict[str, ArrayDecl] = Field(default_factory=dict)
    meta_max: int = Field(default=4096, ge=0, le=1 << 20)
    cells: int = Field(default=3, ge=2, le=64, description="slot cells")
    depth: int = Field(default=8, ge=2, le=1024, description="ring depth")
    policy: Literal["overwrite", "block"] = "overwrite"
    max_readers: int = Field(default=8, ge=1, le=32)

    def message_spec(self) -> MessageSpec:
        return MessageSpec(tuple(ArraySpec(n, a.dtype, tuple(a.shape)) for n, a in self.arrays.items()),
                           meta_max=self.meta_max)


class RestartDecl(Strict):
    policy: Literal["never", "on-failure", "always"] = "never"
    max: int = Field(default=3, ge=0)
    backoff_s: float = Field(default=0.5, ge=0)


class StageDecl(Strict):
    impl: str
    rate_hz: float | None = Field(default=None, gt=0, le=1000)
    trigger: str | None = None
    budget_ms: float = Field(gt=0)
    reads: list[str] = Field(default_factory=list)
    writes: list[str] = Field(default_factory=list)
    params: dict[str, Any] = Field(default_factory=dict)
    restart: RestartDecl = Field(default_factory=RestartDecl)
    cpu: list[int] | None = None
    threads: int | None = Field(default=None, ge=1, le=64)
    # copy: slot inputs are copied out before step(). borrow: step() gets read-only views of the
    # slot cells (no copy); its outputs are committed only if those stayed whole, else dropped and
    # counted as torn inputs. For steps shorter than (cells - 1) writer periods.
    inputs: Literal["copy", "borrow"] = "copy"

    @field_validator("impl")
    @classmethod
    def _impl_form(cls, v: str) -> str:
        if not IMPL.match(v):
            raise ValueError(f"expected 'package.module:Class', got {v!r}")
        return v

    @model_validator(mode="after")
    def _one_driver(self) -> StageDecl:
        if (self.rate_hz is None) == (self.trigger is None):
            raise ValueError("give exactly one of rate_hz (a timer) or trigger (a channel)")
        return self

    @property
    def hang_timeout_s(self) -> float:
        """A running stage silent for this long is taken as hung (a step may take 20 budgets)."""
        return max(5.0, 20 * self.budget_ms / 1000)

    @property
    def thread_count(self) -> int:
        """Threads for the stage's pools (torch, OpenMP, BLAS): its own setting, else its CPU count."""
        if self.threads is not None:
            return self.threads
        return len(self.cpu) if self.cpu else 1


class Graph(Strict):
    clock: Literal["real", "sync"] = "real"
    channels: dict[str, ChannelDecl] = Field(default_factory=dict)
    stages: dict[str, StageDecl]

    def with_clock(self, clock: str | None) -> Graph:
        return self if clock is None else self.model_copy(update={"clock": clock})

    def writer_of(self, channel: str) -> str | None:
        return next((s for s, d in self.stages.items() if channel in d.writes), None)


def _path(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _explain(err: dict[str, Any], model: type[BaseModel] | None) -> str:
    if err["type"] == "extra_forbidden":
        fields = ", ".join(model.model_fields) if model is not None else ""
        return f"unknown key (expected one of: {fields})" if fields else "unknown key"
    if err["type"] == "missing":
        return "required field is missing"
    msg = err["msg"]
    return msg[len("Value error, "):] if msg.startswith("Value error, ") else msg


def _model_at(loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The schema class a location's last key belongs to (to list the keys it accepts)."""
    model: type[BaseModel] | None = Graph
    i = 0
    while model is not None and i < len(loc) - 1:
        field = model.model_fields.get(str(loc[i]))
        if field is None:
            return None
        ann = field.annotation
        nxt = {"channels": ChannelDecl, "stages": StageDecl, "arrays": ArrayDecl, "restart": RestartDecl}
        if str(loc[i]) in ("channels", "stages", "arrays"):
            model, i = nxt[str(loc[i])], i + 2
        elif isinstance(ann, type) and issubclass(ann, BaseModel):
            model, i = ann, i + 1
        else:
            return None
    return model


def parse_graph(doc: Any, file: str) -> Graph:
    """Validate a loaded YAML document; the first problem becomes a GraphError."""
    if not isinstance(doc, dict):
        raise GraphError(file, "", "expected a mapping with 'stages' (and 'channels', 'clock')")
    try:
        graph = Graph.model_validate(doc)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(err["loc"])
        raise GraphError(file, _path(loc), _explain(err, _model_at(loc))) from None
    for kind, names in (("channels", graph.channels), ("stages", graph.stages)):
        for name in names:
            if not NAME.match(name):
                raise GraphError(file, f"{kind}.{name}", "name must start with a letter and hold only "
                                 "letters, digits, '_' or '-' (at most 48)")
    for name, ch in graph.channels.items():
        try:
            ch.message_spec()
        except SpecError as exc:
            raise GraphError(file, f"channels.{name}.arrays", str(exc)) from None
    return graph


def load_graph(path: str | Path) -> Graph:
    """Read and validate a graph file (schema only; `pipeline.checks` does the cross-checks)."""
    file = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise GraphError(file, "", "not a UTF-8 text file") from None
    except FileNotFoundError:
        raise GraphError(file, "", "no such file") from None
    except OSError as exc:
        raise GraphError(file, "", f"cannot read: {exc.strerror}") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise GraphError(file, "", f"{where}not valid YAML ({problem})") from None
    return parse_graph(doc, file)
