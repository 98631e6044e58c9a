"""Latency models for the lockstep clock: how long a stage's step (or a VLM request) takes in virtual time.

A graph's stage may set `latency:` (and `--set stages.S.latency.fixed_ms=300` works):

    latency: {fixed_ms: 300}                                        # always 300 ms
    latency: {lognormal: {median_ms: 800, sigma: 0.4, floor_ms: 200}}
    latency: {empirical: {run: runs/2026-12-17_1200, scale: 0.5}}   # drawn from that run's step times
    latency: {measured: true}                                       # the step's own wall time (the default)

and per request kind for a stage that models its requests' latency itself (the VLM stage):

    latency: {fixed_ms: 1000, kinds: {choose: {fixed_ms: 600, per_candidate_ms: 150}, verify: {fixed_ms: 400}}}

Every draw is keyed by (seed, stage, episode, step or request), never taken from a shared stream, so
one episode's draws do not depend on another's (`keyed_rng`).
"""

from __future__ import annotations

import json
import math
import zlib
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

Kind = Literal["choose", "verify", "synonyms"]


def key_int(part: int | str) -> int:
    """A part of a draw's key as a non-negative integer (strings by CRC-32: stable across runs)."""
    return part if isinstance(part, int) and part >= 0 else zlib.crc32(str(part).encode())


def keyed_rng(seed: int, *key: int | str) -> np.random.Generator:
    """A generator for one draw site: the same key gives the same numbers in every run."""
    return np.random.default_rng([key_int(seed), *(key_int(k) for k in key)])


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Lognormal(_Strict):
    median_ms: float = Field(gt=0)
    sigma: float = Field(default=0.3, ge=0)
    floor_ms: float = Field(default=0.0, ge=0)


class Empirical(_Strict):
    run: str  # a finished run folder (its trace.json) or a `latencies.json` ({stage: [ms, ...]})
    stage: str | None = None  # whose step times (default: the stage of the same name)
    scale: float = Field(default=1.0, gt=0)


class LatencySpec(_Strict):
    """One model: exactly one of fixed_ms, lognormal, empirical, measured (none given: measured)."""

    fixed_ms: float | None = Field(default=None, ge=0)
    lognormal: Lognormal | None = None
    empirical: Empirical | None = None
    measured: bool = False
    per_candidate_ms: float = Field(default=0.0, ge=0)  # added per frontier of a `choose` request
    kinds: dict[Kind, LatencySpec] = Field(default_factory=dict)  # a request kind's own model

    @model_validator(mode="after")
    def _one_model(self) -> LatencySpec:
        given = [k for k in ("fixed_ms", "lognormal", "empirical") if getattr(self, k) is not None]
        if self.measured:
            given.append("measured")
        if len(given) > 1:
            raise ValueError(f"give one latency model, not {' and '.join(given)}")
        return self

    @property
    def model_name(self) -> str:
        for k in ("fixed_ms", "lognormal", "empirical"):
            if getattr(self, k) is not None:
                return k
        return "measured"


class LatencyModel:
    """A spec made ready to draw from: empirical samples loaded once."""

    def __init__(self, spec: LatencySpec | None, stage: str, seed: int):
        self.spec = spec or LatencySpec()
        self.stage = stage
        self.seed = seed
        self.samples_ms = _load_samples(self.spec.empirical, stage) if self.spec.empirical else None
        self.kinds = {k: LatencyModel(s, stage, seed) for k, s in self.spec.kinds.items()}

    @property
    def measured(self) -> bool:
        return self.spec.model_name == "measured"

    def draw_ns(self, measured_ns: int, *key: int | str, kind: str | None = None, candidates: int = 0) -> int:
        """The latency of one step (or request `kind`) keyed by `key`; `measured_ns` is its wall time."""
        if kind is not None and kind in self.kinds:
            return self.kinds[kind].draw_ns(measured_ns, *key, candidates=candidates)
        s = self.spec
        extra_ms = s.per_candidate_ms * candidates
        if s.fixed_ms is not None:
            return _ns(s.fixed_ms + extra_ms)
        if s.lognormal is not None:
            ln = s.lognormal
            x = keyed_rng(self.seed, "latency", self.stage, kind or "", *key).standard_normal()
            return _ns(max(ln.floor_ms, ln.median_ms * math.exp(ln.sigma * x)) + extra_ms)
        if self.samples_ms is not None:
            rng = keyed_rng(self.seed, "latency", self.stage, kind or "", *key)
            return _ns(float(self.samples_ms[rng.integers(len(self.samples_ms))]) * s.empirical.scale + extra_ms)
        return max(0, int(measured_ns) + _ns(extra_ms))

    def describe(self) -> dict:
        """What lockstep.json records of this model."""
        doc = self.spec.model_dump(mode="json", exclude_defaults=True) or {"measured": True}
        if self.samples_ms is not None:
            doc["empirical_samples"] = len(self.samples_ms)
            doc["empirical_p50_ms"] = round(float(np.median(self.samples_ms)), 3)
        return doc


def _ns(ms: float) -> int:
    return max(0, round(ms * 1e6))


def _load_samples(emp: Empirical, stage: str) -> np.ndarray:
    """Step times in ms of `emp.stage` (or `stage`) from a run folder's trace.json or a latencies.json."""
    from pipeline.errors import UserError

    name = emp.stage or stage
    path = Path(emp.run)
    if path.is_dir():
        path = path / "latencies.json" if (path / "latencies.json").exists() else path / "trace.json"
    if not path.exists():
        raise UserError(f"latency.empirical.run: {emp.run}: no trace.json or latencies.json there")
    doc = json.loads(path.read_text())
    ms = doc.get(name) if "traceEvents" not in doc else step_times_ms(doc).get(name)
    if not ms:
        raise UserError(f"latency.empirical.run: {path}: no step times of stage {name!r}")
    return np.asarray(ms, float)


def step_times_ms(trace: dict) -> dict[str, list[float]]:
    """Each stage's step durations (wall ms) from a Chrome trace written by a run."""
    names = {e["tid"]: e["args"]["name"] for e in trace["traceEvents"] if e.get("name") == "thread_name"}
    out: dict[str, list[float]] = {}
    for e in trace["traceEvents"]:
        if e.get("ph") == "X":
            wall = (e.get("args") or {}).get("wall_ms")
            out.setdefault(names.get(e["tid"], e["name"]), []).append(wall if wall is not None else e["dur"] / 1e3)
    return out
