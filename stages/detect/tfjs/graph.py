"""GraphModel: parse a TF.js model.json, compile each node once, run the subgraph outputs need."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pipeline.errors import UserError
from stages.detect.tfjs.fast import VARIANTS, optimize
from stages.detect.tfjs.kernels import _tf
from stages.detect.tfjs.ops import _BUILDERS
from stages.detect.tfjs.types import OpFn, Value, _a_type, _CompileError, _Node, _torch_dtype
from stages.detect.tfjs.weights import decode_weights, read_model_files


@dataclass
class _Plan:
    consts: list[tuple[int, list[Value]]]
    feeds: list[tuple[str, int, torch.dtype, tuple[int, ...] | None]]  # feed key, slot, dtype, declared shape
    steps: list[tuple[OpFn, list[tuple[int, int]], int, tuple[int, ...]]]  # fn, input (slot, index)s, slot, frees
    names: list[str]  # node of each step, for error messages
    outputs: list[tuple[str, int, int]]  # name, slot, index


# ---------------------------------------------------------------- the model

class GraphModel:
    """A TF.js graph model compiled to torch closures; `run` feeds inputs and fetches named outputs."""

    def __init__(self, spec: dict, weights: Mapping[str, np.ndarray], source: str = "model.json",
                 variant: str = "reference"):
        if variant not in VARIANTS:
            raise UserError(f"{source}: runner variant must be one of {', '.join(VARIANTS)}, not {variant!r}")
        self.source = source
        self.variant = variant
        try:
            raw_nodes = spec["modelTopology"]["node"]
            if not isinstance(raw_nodes, list):
                raise TypeError("modelTopology.node is not a list")
        except (TypeError, KeyError) as exc:
            raise UserError(f"{source}: not a TF.js graph model: no modelTopology.node ({exc!r})") from None
        fmt = spec.get("format")
        if fmt not in (None, "graph-model"):
            raise UserError(f"{source}: format is {fmt!r}, expected 'graph-model'")
        self.nodes: dict[str, _Node] = {}
        for i, n in enumerate(raw_nodes):
            try:
                name, op = str(n["name"]), str(n["op"])
                inputs = [_parse_input(s) for s in n.get("input", []) if not s.startswith("^")]
                attr = dict(n.get("attr", {}))
            except (TypeError, KeyError, AttributeError, ValueError) as exc:
                raise UserError(f"{source}: modelTopology.node[{i}] is malformed ({exc!r})") from None
            if name in self.nodes:
                raise UserError(f"{source}: duplicate node name {name}")
            self.nodes[name] = _Node(name, op, inputs, attr)
        for node in self.nodes.values():
            for src, _ in node.inputs:
                if src not in self.nodes:
                    raise UserError(f"{source}: node {node.name} reads {src}, which names no node")
        self.consts: dict[str, torch.Tensor] = {}
        for node in self.nodes.values():
            if node.op == "Const":
                if node.name not in weights:
                    raise UserError(f"{source}: constant {node.name} has no entry in the weights manifest")
                self.consts[node.name] = torch.from_numpy(np.array(weights[node.name], order="C"))
        self.inputs = [n.name for n in self.nodes.values() if n.op == "Placeholder"]
        read = {src for n in self.nodes.values() for src, _ in n.inputs}
        self.outputs = [n.name for n in self.nodes.values() if n.op != "Const" and n.name not in read]
        self._fns: dict[str, OpFn] = {}
        for node in self.nodes.values():
            if node.op in ("Const", "Placeholder"):
                continue
            builder = _BUILDERS.get(node.op)
            if builder is None:
                raise UserError(f"{source}: unsupported op {node.op} in node {node.name}")
            try:
                self._fns[node.name] = builder(node, self)
            except (_CompileError, ValueError, TypeError, KeyError) as exc:  # bad attrs: base64, ints, lists
                raise UserError(f"{source}: node {node.name} ({node.op}): {exc}") from None
        self._fused: set[str] = set()  # nodes whose value a faster variant computes inside their consumer
        if variant != "reference":
            self.nodes, self._fns, self._fused = optimize(self, variant)
        self._plans: dict[tuple[tuple[str, ...], tuple[str, ...]], _Plan] = {}

    # -- construction

    @classmethod
    def load(cls, model_json: Path, variant: str = "reference") -> GraphModel:
        """Parse model.json and its weight shards (paths relative to the json); UserError names a bad file.

        `variant`: 'reference' (the TF.js-faithful closures), 'fast' or 'bf16' (stages.detect.tfjs.fast).
        """
        spec, weights = read_model_files(model_json)
        return cls(spec, weights, Path(model_json).name, variant)

    @classmethod
    def from_spec(cls, spec: dict, data: bytes = b"", source: str = "model.json", variant: str = "reference"
                  ) -> GraphModel:
        """A model from an in-memory model.json dict and its concatenated weight bytes (tests, tools)."""
        return cls(spec, decode_weights(spec.get("weightsManifest", []), data, source), source, variant)

    # -- compile helpers used by the op builders

    def input_shape(self, name: str) -> tuple[int, ...] | None:
        """The declared shape of a Placeholder (-1 for free dimensions), None if unknown."""
        node = self.nodes.get(name)
        if node is None or node.op != "Placeholder":
            raise UserError(f"{self.source}: no graph input {name}")
        return _placeholder_shape(node)

    def const_value(self, ref: tuple[str, int]) -> np.ndarray | None:
        """The value of a constant input at compile time, or None if it is computed."""
        name, idx = ref
        t = self.consts.get(name)
        return t.numpy() if t is not None and idx == 0 else None

    # -- execution

    def _plan(self, outputs: tuple[str, ...], feeds: tuple[str, ...]) -> _Plan:
        key = (outputs, feeds)
        if key in self._plans:
            return self._plans[key]
        fed = {}
        for f in feeds:
            name, idx = _parse_input(f)
            if name not in self.nodes or idx != 0:
                raise UserError(f"{self.source}: no graph input {f}")
            fed[name] = f
        wanted = []
        for o in outputs:
            name, idx = _parse_input(o)
            if name not in self.nodes:
                raise UserError(f"{self.source}: no node {name} to fetch")
            if name in self._fused:
                raise UserError(f"{self.source}: node {name} is fused into its consumer in runner variant "
                                f"{self.variant}; fetch it from the reference variant")
            wanted.append((o, name, idx))
        order: list[str] = []
        state: dict[str, int] = {}  # 1 visiting, 2 done
        for _, root, _ in wanted:
            stack = [(root, False)]
            while stack:
                name, expanded = stack.pop()
                if expanded:
                    state[name] = 2
                    order.append(name)
                    continue
                if state.get(name) == 2:
                    continue
                if state.get(name) == 1:
                    raise UserError(f"{self.source}: the graph has a cycle through {name}")
                state[name] = 1
                stack.append((name, True))
                node = self.nodes[name]
                if name in fed or node.op in ("Const", "Placeholder"):
                    continue
                for src, _ in reversed(node.inputs):
                    if state.get(src) != 2:
                        if state.get(src) == 1:
                            raise UserError(f"{self.source}: the graph has a cycle through {src}")
                        stack.append((src, False))
        slot = {name: i for i, name in enumerate(order)}
        consts, feed_list, steps = [], [], []
        last_use: dict[str, int] = {}
        for name in order:
            node = self.nodes[name]
            if name in fed:
                shape = _placeholder_shape(node) if node.op == "Placeholder" else None
                dtype = _torch_dtype(_a_type(node.attr, "dtype")) if node.op == "Placeholder" else None
                feed_list.append((fed[name], slot[name], dtype, shape))
            elif node.op == "Const":
                consts.append((slot[name], [(self.consts[name], False)]))
            elif node.op == "Placeholder":
                raise UserError(f"{self.source}: input {name} is needed for {', '.join(outputs)} but not given")
            else:
                for src, _ in node.inputs:
                    last_use[src] = len(steps)
                steps.append([self._fns[name], [(slot[s], i) for s, i in node.inputs], slot[name], ()])
        keep = {name for _, name, _ in wanted}
        frees: dict[int, list[int]] = {}
        for src, step in last_use.items():
            if src not in keep and self.nodes[src].op != "Const":
                frees.setdefault(step, []).append(slot[src])
        for i, step in enumerate(steps):
            step[3] = tuple(frees.get(i, ()))
        plan = _Plan(consts=consts, feeds=feed_list, steps=[tuple(s) for s in steps],
                     names=[n for n in order if n not in fed and self.nodes[n].op not in ("Const", "Placeholder")],
                     outputs=[(o, slot[n], i) for o, n, i in wanted])
        self._plans[key] = plan
        return plan

    def run(self, inputs: Mapping[str, np.ndarray | torch.Tensor], outputs: Sequence[str]) -> dict[str, np.ndarray]:
        """Feed `inputs` (TF layouts) and return the named `outputs` ('name' or 'name:1') as numpy arrays."""
        plan = self._plan(tuple(outputs), tuple(sorted(inputs)))
        env: list = [None] * (len(plan.consts) + len(plan.feeds) + len(plan.steps))
        with torch.inference_mode():
            for s, vals in plan.consts:
                env[s] = vals
            for key, s, dtype, shape in plan.feeds:
                env[s] = [self._feed(key, inputs[key], dtype, shape)]
            step = 0
            try:
                for step, (fn, refs, s, frees) in enumerate(plan.steps):  # noqa: B007 (step names a failure)
                    env[s] = fn([env[a][b] for a, b in refs])
                    for f in frees:
                        env[f] = None
            except (RuntimeError, ValueError, IndexError) as exc:
                node = self.nodes[plan.names[step]]
                raise UserError(f"{self.source}: node {node.name} ({node.op}) failed: {exc}") from exc
            return {name: _numpy(_tf(env[s][idx])) for name, s, idx in plan.outputs}

    def _feed(self, key: str, value: np.ndarray | torch.Tensor, dtype: torch.dtype | None,
              shape: tuple[int, ...] | None) -> Value:
        t = value if isinstance(value, torch.Tensor) else torch.from_numpy(np.array(value, order="C"))
        if dtype is not None and t.dtype != dtype:
            t = t.to(dtype)
        if shape is not None and (len(shape) != t.dim()
                                  or any(d >= 0 and d != s for d, s in zip(shape, t.shape, strict=True))):
            raise UserError(f"{self.source}: input {key} has shape {tuple(t.shape)}, the graph expects {shape}")
        if t.dim() == 4 and t.is_floating_point():
            x = t.permute(0, 3, 1, 2)
            if self.variant != "reference":  # oneDNN keeps the input's layout: a non-NHWC feed makes the whole net NCHW
                x = x.contiguous(memory_format=torch.channels_last)
            return x, True
        return t, False


def _numpy(t: torch.Tensor) -> np.ndarray:
    if t.dtype == torch.bfloat16:  # numpy has no bfloat16
        t = t.float()
    return t.contiguous().numpy().copy()


def _parse_input(s: str) -> tuple[str, int]:
    name, sep, idx = s.rpartition(":")
    if sep and idx.isdigit():
        return name, int(idx)
    return s, 0


def _placeholder_shape(node: _Node) -> tuple[int, ...] | None:
    shape = node.attr.get("shape", {}).get("shape")
    if not shape or shape.get("unknownRank"):
        return None
    return tuple(int(d.get("size", -1)) for d in shape.get("dim", []))
