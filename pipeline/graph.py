"""Graph files (contract): the typed schema, loading, and the one-line errors that name the field.

    clock: real | sync | lockstep
    seed: 0                 # keys every random draw of a lockstep run (and the stages' own noise)
    channels:
      frames: {kind: slot, cells: 3, meta_max: 4096, arrays: {rgb: {dtype: uint8, shape: [240, 320, 3]}}}
      events: {kind: ring, depth: 16, policy: overwrite}
    stages:
      camera: {impl: stages.toy:FrameSource, rate_hz: 30, budget_ms: 10, writes: [frames]}
      relay:  {impl: stages.toy:PassThrough, trigger: in, budget_ms: 5, reads: {in: frames}, writes: {out: events}}

A channel's `arrays` and `meta_max` may be left out: they then come from its writer's port
(`pipeline.layouts`: `events` above carries what `frames` does); `pipeline.checks.resolve_graph`
fills them in. `reads`/`writes` map the stage's ports to channels (a list maps each port to the channel of its
name); `trigger` names a read port. A file may start from another (`extends: base.yaml`, relative
to the file): mappings merge key by key, any other value replaces, and `null` removes a key (a
stage, a channel, a param). `overrides` (`stages.mapper.params.px_per_m=10`, the CLI's `--set`)
apply after that, and the result is validated like the file.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from pipeline.errors import GraphError
from pipeline.latency import LatencySpec
from shm import ArraySpec, MessageSpec, SpecError
from shm.layout import MAX_META_BYTES

DEFAULT_META_MAX = 4096  # a channel's meta_max where neither the file nor a bounded meta schema gives one
NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,47}$")
IMPL = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ArrayDecl(Strict):
    dtype: str
    shape: list[int] = Field(default_factory=list)


class ChannelDecl(Strict):
    kind: Literal["slot", "ring"]
    # None: taken from the writer's port (pipeline.layouts); given arrays override the port's, one by one
    arrays: dict[str, ArrayDecl] | None = None
    meta_max: int | None = Field(default=None, ge=0, le=MAX_META_BYTES)  # None: the port's meta worst case
    cells: int = Field(default=3, ge=2, le=64, description="slot cells")
    depth: int = Field(default=8, ge=2, le=1024, description="ring depth")
    policy: Literal["overwrite", "block"] = "overwrite"
    max_readers: int = Field(default=8, ge=1, le=32)

    @property
    def resolved(self) -> bool:
        return self.arrays is not None and self.meta_max is not None

    def message_spec(self) -> MessageSpec:
        """The channel's spec; its layout must be resolved (`pipeline.checks.resolve_graph`)."""
        if self.arrays is None or self.meta_max is None:
            raise RuntimeError("the channel's layout is not resolved (pipeline.checks.resolve_graph)")
        return self.declared_spec()

    def declared_spec(self) -> MessageSpec:
        """The spec of what the file declares (what it leaves out: no arrays, the default meta_max)."""
        return MessageSpec(tuple(ArraySpec(n, a.dtype, tuple(a.shape)) for n, a in (self.arrays or {}).items()),
                           meta_max=DEFAULT_META_MAX if self.meta_max is None else self.meta_max)


class RestartDecl(Strict):
    policy: Literal["never", "on-failure", "always"] = "never"
    max: int = Field(default=3, ge=0)
    backoff_s: float = Field(default=0.5, ge=0)
    # once the stage has failed for good (no restart left): the others go on, or the run stops
    # (its figures would describe a pipeline without the stage; what was measured is still written)
    on_give_up: Literal["continue", "stop"] = "continue"


class StageDecl(Strict):
    impl: str
    rate_hz: float | None = Field(default=None, gt=0, le=1000)
    trigger: str | None = None
    budget_ms: float = Field(gt=0)
    reads: dict[str, str] = Field(default_factory=dict)  # port -> channel
    writes: dict[str, str] = Field(default_factory=dict)
    params: dict[str, Any] = Field(default_factory=dict)
    restart: RestartDecl = Field(default_factory=RestartDecl)
    cpu: list[int] | None = None
    threads: int | None = Field(default=None, ge=1, le=64)
    # copy: slot inputs are copied out before step(). borrow: step() gets read-only views of the
    # slot cells (no copy); its outputs are committed only if those stayed whole, else dropped and
    # counted as torn inputs. For steps shorter than (cells - 1) writer periods.
    inputs: Literal["copy", "borrow"] = "copy"
    # lockstep: how long a step takes in virtual time (pipeline.latency); None: its own wall time
    latency: LatencySpec | None = None

    @field_validator("reads", "writes", mode="before")
    @classmethod
    def _ports(cls, v: Any) -> Any:
        """A list names ports that read (write) the channels of the same name."""
        if isinstance(v, list):
            dup = next((c for i, c in enumerate(v) if c in v[:i]), None)
            if dup is not None:
                raise ValueError(f"channel {dup!r} is listed twice")
            if not all(isinstance(c, str) for c in v):
                raise ValueError("expected channel names")
            return {c: c for c in v}
        return v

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
    clock: Literal["real", "sync", "lockstep"] = "real"
    seed: int = Field(default=0, ge=0)
    channels: dict[str, ChannelDecl] = Field(default_factory=dict)
    stages: dict[str, StageDecl]

    def with_clock(self, clock: str | None) -> Graph:
        return self if clock is None else self.model_copy(update={"clock": clock})

    def writer_of(self, channel: str) -> str | None:
        return next((s for s, d in self.stages.items() if channel in d.writes.values()), None)

    @property
    def resolved(self) -> bool:
        """Every channel's layout is known (taken from the writers' ports where the file left it out)."""
        return all(c.resolved for c in self.channels.values())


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
        nxt = {"channels": ChannelDecl, "stages": StageDecl, "arrays": ArrayDecl, "restart": RestartDecl,
               "kinds": LatencySpec}
        if str(loc[i]) in ("channels", "stages", "arrays", "kinds"):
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
            ch.declared_spec()
        except SpecError as exc:
            raise GraphError(file, f"channels.{name}.arrays", str(exc)) from None
    return graph


def _read_doc(path: Path, file: str) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise GraphError(file, "", "not a UTF-8 text file") from None
    except FileNotFoundError:
        raise GraphError(file, "", "no such file") from None
    except OSError as exc:
        raise GraphError(file, "", f"cannot read: {exc.strerror}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise GraphError(file, "", f"{where}not valid YAML ({problem})") from None


def merge(base: Any, over: Any) -> Any:
    """`over` on top of `base`: mappings merge key by key, `None` removes a key, anything else replaces.

    A mapping that names an implementation (a `name` key: a backend's or an executor's config) is
    replaced whole by one that names another: `{name: semantic}` over `{name: centernet, runner: auto-320}`
    is `{name: semantic}`, not a semantic config holding centernet's `runner`. The same name (or no
    `name` in the overlay) merges key by key as any mapping.
    """
    if not (isinstance(base, dict) and isinstance(over, dict)):
        return over
    if "name" in base and "name" in over and base["name"] != over["name"]:
        return {k: v for k, v in over.items() if v is not None}
    out = dict(base)
    for k, v in over.items():
        if v is None:
            out.pop(k, None)
        else:
            out[k] = merge(out.get(k), v)
    return out


def load_doc(path: str | Path, _chain: tuple[str, ...] = ()) -> Any:
    """The YAML document of a graph file with its `extends` chain resolved (not yet validated)."""
    file = str(path)
    doc = _read_doc(Path(path), file)
    if not isinstance(doc, dict) or "extends" not in doc:
        return doc
    base_name = doc.pop("extends")
    if not isinstance(base_name, str):
        raise GraphError(file, "extends", "expected the path of a graph file")
    base_path = Path(path).parent / base_name
    key = str(base_path.resolve())
    if key in _chain or key == str(Path(path).resolve()):
        raise GraphError(file, "extends", f"{base_name} extends itself (through {' -> '.join(_chain) or file})")
    try:
        base = load_doc(base_path, (*_chain, str(Path(path).resolve())))
    except GraphError as exc:
        raise GraphError(file, "extends", f"{base_name}: {exc.path + ': ' if exc.path else ''}{exc.message}") from None
    if not isinstance(base, dict):
        raise GraphError(file, "extends", f"{base_name} is not a graph file (expected a mapping)")
    return merge(base, doc)


def apply_override(doc: dict[str, Any], assignment: str, file: str) -> None:
    """`a.b.c=VALUE` (VALUE read as YAML: 3, true, [1, 2], text) set in the document, in place."""
    key, sep, raw = assignment.partition("=")
    parts = key.strip().split(".")
    if not sep or not all(parts):
        raise GraphError(file, "--set", f"{assignment!r}: expected FIELD=VALUE, e.g. stages.sim.params.limit=3")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    node: Any = doc
    for depth, part in enumerate(parts[:-1]):
        if isinstance(node, dict) and part in ("reads", "writes") and isinstance(node.get(part), list):
            node[part] = {c: c for c in node[part]}  # the list form, as a port map to change one entry
        if not isinstance(node, dict):
            raise GraphError(file, ".".join(parts[:depth]), f"--set {key}: not a mapping")
        if part not in node:
            if depth == 1 and parts[0] in ("stages", "channels"):
                names = ", ".join(node) or "none"
                raise GraphError(file, ".".join(parts[: depth + 1]), f"--set {key}: no such {parts[0][:-1]} "
                                                                     f"(the graph's {parts[0]}: {names})")
            node[part] = {}
        node = node[part]
    if not isinstance(node, dict):
        raise GraphError(file, ".".join(parts[:-1]), f"--set {key}: not a mapping")
    node[parts[-1]] = value


def load_graph(path: str | Path, overrides: Sequence[str] = ()) -> Graph:
    """Read a graph file (and what it extends), apply `overrides`, validate the schema
    (`pipeline.checks` does the cross-checks)."""
    file = str(path)
    doc = load_doc(path)
    if overrides and isinstance(doc, dict):
        for assignment in overrides:
            apply_override(doc, assignment, file)
    return parse_graph(doc, file)
