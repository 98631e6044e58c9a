"""Hand-made eval folders for the evaluation's tests: cells, markers, run folders with the episode
rows the sim and detector would write; and a stand-in episode stage for plans (no simulator)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pydantic import BaseModel, Field

from pipeline.evaluation.plan import Cell, EpisodeRef
from pipeline.ports import Array, Port
from pipeline.stage import Stage, StageParams

GAP_EDGES = [0, 10, 20, 35, 50, 70, 100, 150, 200, 300, 500, 1000, 2000, 5000, "inf"]


class NoiseConfig(BaseModel):
    name: str = "noise"
    seed: int = 0


class EpisodeSourceParams(StageParams):
    episodes: str = ""
    first: int = 0
    stride: int = 1
    limit: int | None = Field(default=None, ge=1)
    seed: int = 0
    noise: NoiseConfig = Field(default_factory=NoiseConfig)


class EpisodeSource(Stage):
    """A STAND-IN with the sim's episode params (for plans; never run)."""

    Params = EpisodeSourceParams
    writes = {"out": Port(arrays={"x": Array("float64", (1,))})}


def graph_file(tmp: Path) -> Path:
    path = tmp / "g.yaml"
    path.write_text("channels:\n  out: {kind: slot}\nstages:\n  sim: {impl: tests.pipeline.evaluation.builders:"
                    "EpisodeSource, rate_hz: 30, budget_ms: 10, writes: [out], params: {stride: 2}}\n")
    return path


def refs(n: int) -> list[EpisodeRef]:
    return [EpisodeRef(i, f"0-{i}", "rtnav/gen-1") for i in range(n)]


def cell(out: Path, agent: str = "a", mode: str = "real", episodes: list[EpisodeRef] | None = None,
         graph_hash: str = "h1", seed: int | None = None, stride: int = 1) -> Cell:
    return Cell(agent, mode, "g.yaml", "real" if mode == "real" else "sync", ["stages.sim.params.episodes=e.json.gz"],
                graph_hash, seed, "e.json.gz", episodes if episodes is not None else refs(4), stride, ["sim"],
                out / agent / mode)


def row(i: int, success: bool, sct: float = 0.0, spl: float = 0.0, fps: float | None = 5.0,
        completion_s: float = 100.0, category: str = "chair", scene: str = "rtnav/gen-1", **extra: Any) -> dict:
    r = {"episode_id": f"0-{i}", "scene_id": scene, "object_category": category, "success": success, "spl": spl,
         "dtg_m": 0.05 if success else 2.0, "sct": sct, "sct_turn_aware": sct * 0.9, "completion_s": completion_s,
         "idle_s": 10.0, "drive_s": 60.0, "turn_s": 30.0, "stationary_s": 12.0,
         "end_reason": "stop: found" if success else "timeout",
         **extra}
    if fps is not None:  # as the detect stage reports it (frames over its stamps' span: about completion_s)
        r["detector_frames"] = round(fps * completion_s)
        r["detection_fps"] = fps
        r["detector_blind_gap_p95_ms"] = 1000.0 / fps
    return r


def write_run(c: Cell, name: str, rows: list[dict], planned: list[EpisodeRef] | None = None,
              merged: bool = True, gaps: list[int] | None = None, state: str = "done",
              graph_hash: str | None = None) -> Path:
    """A run folder of cell `c` holding `rows`, its marker beside it; merged=False: only the stages'
    records, as a run interrupted before it joined them."""
    run = c.folder / name
    run.mkdir(parents=True)
    marker = {**c.marker(), "episodes": [e.episode_id for e in planned or []], "state": state}
    if graph_hash is not None:
        marker["graph_hash"] = graph_hash
    (c.folder / f"{name}.json").write_text(json.dumps(marker))
    if merged:
        (run / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        (run / "summary.json").write_text(json.dumps({"episodes": len(rows), "stop_reason": "finished"}))
        counts = gaps if gaps is not None else [0, 0, 0, 0, 0, 3, 5, 1, 0, 0, 0, 0, 0, 0]
        (run / "profile.json").write_text(json.dumps({"stages": {"detector": {
            "impl": "stages.detect.stage:DetectStage", "blind_gap_hist": {"edges_ms": GAP_EDGES, "counts": counts}}}}))
    else:
        rec = run / "records" / "episodes"
        rec.mkdir(parents=True)
        sim = [{"key": k, **{f: v for f, v in r.items() if not f.startswith("detect")}} for k, r in enumerate(rows)]
        det = [{"key": k, **{f: v for f, v in r.items() if f.startswith("detect")}} for k, r in enumerate(rows)]
        (rec / "sim.jsonl").write_text("".join(json.dumps(r) + "\n" for r in sim) + '{"key": 9, "succ')
        (rec / "detector.jsonl").write_text("".join(json.dumps(r) + "\n" for r in det))
    return run


def write_eval(out: Path, agents: dict[str, dict[str, list[dict]]], declared: dict[str, list[str]] | None = None,
               modes: tuple[str, ...] = ("sync", "real")) -> None:
    """An eval folder: eval.json and one run per agent and mode holding its rows."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "eval.json").write_text(json.dumps({
        "modes": list(modes), "clock": "wall", "seed": 0, "episodes_file": "e.json.gz", "machine": "test machine",
        "commit": "abc1234", "command": ["python", "-m", "pipeline", "eval"],
        "agents": {n: {"graph": "g.yaml", "modes": (declared or {}).get(n, list(modes))} for n in agents}}))
    for name, by_mode in agents.items():
        for mode, rows in by_mode.items():
            write_run(cell(out, name, mode), "r0000", rows)
