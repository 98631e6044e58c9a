"""The `oracle` backend: a STAND-IN for a large VLM on a GPU, answering from the simulator's
privileged ground truth (`truth` channel) with a set accuracy and an emulated latency. It never
looks at the request's words or its picture, only at the candidates' world points; use it to measure the agent's
own logic (the ceiling), never as the agent's perception.

- verify: yes when the candidate's point (the planner sends the object's core, where its boxes'
  points are) is within `truth.radius_m` of a goal object's centre; the answer is flipped with
  probability 1 - `verify_accuracy` (seeded per request).
- choose: the candidate point nearest any goal object in a straight line (not geodesic: the
  stand-in has no map); with probability 1 - `choose_accuracy` a uniformly drawn other one.
  probs ∝ exp(-distance / `choose_scale_m`), with the chosen one's and the best one's swapped
  when the choice was flipped, so `choice` is always the argmax of `probs`.
- synonyms: from a small table (`SYNONYMS`); candidates given: those in the table's entry.
- latency: `median_ms` times exp(`sigma` x N(0, 1)) (lognormal; sigma 0: fixed), drawn per request
  from the seed: the answer is held and published on the first step after stamp + latency.
"""

from __future__ import annotations

import math
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from stages.common.messages import TruthMeta
from stages.vlm.backends.base import Backend, BackendConfig, Job, Result
from stages.vlm.errors import VlmFailure
from stages.vlm.scoring import normalise_label

# Aliases a large VLM would propose for the categories the simulator places (and HM3D's names).
SYNONYMS: dict[str, list[str]] = {
    "couch": ["sofa"],
    "sofa": ["couch"],
    "tv": ["television", "tv monitor"],
    "tv monitor": ["television", "tv"],
    "television": ["tv", "tv monitor"],
    "plant": ["potted plant", "houseplant"],
    "potted plant": ["houseplant", "plant"],
    "bed": [],
    "chair": [],
    "toilet": [],
    "table": [],
    "bathtub": ["bath"],
    "sink": ["washbasin"],
    "refrigerator": ["fridge"],
    "cabinet": ["cupboard"],
    "lamp": [],
}


class OracleConfig(BackendConfig):
    name: Literal["oracle"] = "oracle"
    stand_in: ClassVar[bool] = True
    verify_accuracy: float = Field(default=0.95, ge=0, le=1)
    choose_accuracy: float = Field(default=0.9, ge=0, le=1)
    p_yes_when_yes: float = Field(default=0.97, ge=0, le=1)  # the p_yes a confident VLM reports
    p_yes_when_no: float = Field(default=0.03, ge=0, le=1)
    choose_scale_m: float = Field(default=2.0, gt=0)
    median_ms: float = Field(default=800.0, ge=0)
    sigma: float = Field(default=0.3, ge=0)  # of log latency; 0: every call takes median_ms
    seed: int = 0

    def build(self, threads: int = 1) -> OracleBackend:
        return OracleBackend(self)


class OracleBackend(Backend):
    name = "oracle"
    inline = True

    def __init__(self, cfg: OracleConfig):
        self.cfg = cfg

    def rng(self, job: Job) -> np.random.Generator:
        """Draws that depend on the request only (episode, id), not on what was served before."""
        r = job.request
        return np.random.default_rng([self.cfg.seed, max(r.index, 0), r.id])

    def latency_ms(self, job: Job) -> float:
        z = float(self.rng(job).standard_normal())  # the first draw of this request's stream
        return self.cfg.median_ms * math.exp(self.cfg.sigma * z)

    def answer(self, job: Job) -> Result:
        rng = self.rng(job)
        rng.standard_normal()  # the latency's draw (latency_ms)
        r = job.request
        if r.kind == "synonyms":
            res = self._synonyms(job)
        else:
            truth = self._truth(job)
            if len(r.points) != len(r.candidates) or not r.points:
                raise VlmFailure("refused", f"{r.kind} request {r.id} has {len(r.points)} points for "
                                            f"{len(r.candidates)} candidates (the oracle reads the points)")
            dist = _distances(r.points, truth)
            res = self._verify(dist, truth, rng) if r.kind == "verify" else self._choose(dist, rng)
        res.ready_ns = job.stamp_ns + int(self.latency_ms(job) * 1e6)
        return res

    def _truth(self, job: Job) -> TruthMeta:
        t = job.truth
        if t is None or t.index != job.request.index:
            raise VlmFailure("unavailable", f"no truth for episode {job.request.index} (the oracle stand-in "
                                            "needs the truth channel)")
        return t

    def _verify(self, dist: np.ndarray, truth: TruthMeta, rng: np.random.Generator) -> Result:
        yes = bool(dist[0] <= truth.radius_m)
        if rng.random() >= self.cfg.verify_accuracy:
            yes = not yes
        return Result(p_yes=self.cfg.p_yes_when_yes if yes else self.cfg.p_yes_when_no)

    def _choose(self, dist: np.ndarray, rng: np.random.Generator) -> Result:
        finite = np.where(np.isfinite(dist), dist, 1e9)
        probs = np.exp(-(finite - finite.min()) / self.cfg.choose_scale_m)
        probs /= probs.sum()
        best = int(np.argmin(finite))
        choice = best
        if len(dist) > 1 and rng.random() >= self.cfg.choose_accuracy:
            others = [i for i in range(len(dist)) if i != best]
            choice = int(others[int(rng.integers(len(others)))])
            probs[[best, choice]] = probs[[choice, best]]
        return Result(choice=choice, probs=[float(p) for p in probs])

    def _synonyms(self, job: Job) -> Result:
        r = job.request
        known = SYNONYMS.get(normalise_label(r.target), [])
        if not r.candidates:
            return Result(synonyms=known[:2])
        yes = [normalise_label(c) in known or normalise_label(c) == normalise_label(r.target) for c in r.candidates]
        return Result(synonyms=[c for c, y in zip(r.candidates, yes, strict=True) if y],
                      probs=[self.cfg.p_yes_when_yes if y else self.cfg.p_yes_when_no for y in yes])


def _distances(points: list[tuple[float, float]], truth: TruthMeta) -> np.ndarray:
    """Each point's straight-line distance to the nearest goal object (inf when there is none)."""
    if not truth.objects:
        return np.full(len(points), np.inf)
    p = np.asarray(points, np.float64)[:, None, :]
    g = np.asarray(truth.objects, np.float64)[None, :, :]
    return np.sqrt(((p - g) ** 2).sum(-1)).min(axis=1)
