"""The lockstep clock on toy graphs: the commit rule, the timer's missed ticks, determinism, the run folder."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from pipeline.graph import parse_graph
from pipeline.lockstep import ORIGIN_NS
from pipeline.lockstep_run import LockstepRun, merge_docs
from pipeline.timer import VirtualTicker
from tests.pipeline.graphs import toy_chain

MS = 1_000_000


def lockstep(tmp_path: Path, doc: dict[str, Any], seconds: float, name: str = "run", in_process: bool = True) -> Path:
    run_dir = tmp_path / name
    run_dir.mkdir()
    LockstepRun(parse_graph({**doc, "clock": "lockstep"}, "<test>"), "<test>", run_dir, duration_s=seconds,
                in_process=in_process).run()
    return run_dir


def spans(run_dir: Path, stage: str) -> list[dict[str, Any]]:
    trace = json.loads((run_dir / "trace.json").read_text())
    tid = next(e["tid"] for e in trace["traceEvents"] if e.get("name") == "thread_name" and e["args"]["name"] == stage)
    return [e for e in trace["traceEvents"] if e.get("ph") == "X" and e["tid"] == tid]


def chain(relay_ms: float, detector_ms: float, camera_hz: float = 30, detector_hz: float = 5) -> dict[str, Any]:
    doc = toy_chain(camera_hz=camera_hz, detector_hz=detector_hz, work_ms=0)
    doc["stages"]["camera"]["latency"] = {"fixed_ms": 0}
    doc["stages"]["relay"]["latency"] = {"fixed_ms": relay_ms}
    doc["stages"]["detector"]["latency"] = {"fixed_ms": detector_ms}
    return doc


def test_virtual_ticker_counts_the_ticks_a_late_start_skips() -> None:
    t = VirtualTicker(30, ORIGIN_NS)
    assert [t.tick_ns(k) - ORIGIN_NS for k in (0, 1, 2, 3, 30)] == [0, 33_333_333, 66_666_666, 100_000_000, 10**9]
    t.take(ORIGIN_NS)
    t.take(t.due_ns() + 70 * MS)  # two whole periods late: ticks 2 and 3 are skipped
    assert (t.missed, t.due_ns() - ORIGIN_NS) == (2, 133_333_333)


def test_a_triggered_stage_takes_the_newest_frame_when_free_and_commits_after_its_latency(tmp_path: Path) -> None:
    run = lockstep(tmp_path, chain(relay_ms=50, detector_ms=10), seconds=0.2)
    relay = spans(run, "relay")
    starts = [round(e["ts"] / 1e3, 3) for e in relay]  # ms on the run's timeline
    # busy 50 ms, then the newest frame at once: at 50 ms frame 2 (33.3 ms); at 100 ms the frame of that very
    # instant (commits come before starts); at 150 ms frame 5 (133.3 ms)
    assert starts[:4] == [0.0, 50.0, 100.0, 150.0]
    assert [e["args"]["in_seq"] for e in relay[:4]] == [1, 2, 4, 5]
    assert [round(e["args"]["input_age_ms"], 3) for e in relay[:4]] == [0.0, 16.667, 0.0, 16.667]
    assert all(e["dur"] == 50_000 for e in relay)  # committed at start + L, whatever the wall time was
    assert all(e["args"]["wall_ms"] < 50 for e in relay)


def test_a_timer_stage_busy_past_its_ticks_counts_them_missed(tmp_path: Path) -> None:
    run = lockstep(tmp_path, chain(relay_ms=1, detector_ms=450, detector_hz=5), seconds=2.0)
    det = spans(run, "detector")
    starts = [round(e["ts"] / 1e3) for e in det]
    assert starts[:3] == [0, 450, 900]  # free at 450 ms: the 200 ms tick was missed, the 400 ms one taken late
    prof = json.loads((run / "profile.json").read_text())["stages"]["detector"]
    assert prof["missed_ticks"] >= 4 and prof["budget_misses"] == prof["steps"]  # 450 ms against a 20 ms budget


def test_the_same_seed_gives_the_same_digests_and_another_seed_other_ones(tmp_path: Path) -> None:
    doc = chain(relay_ms=0, detector_ms=0)
    doc["stages"]["relay"]["latency"] = {"lognormal": {"median_ms": 20, "sigma": 0.8}}
    a = json.loads((lockstep(tmp_path, doc, 1.0, "a") / "lockstep.json").read_text())
    b = json.loads((lockstep(tmp_path, doc, 1.0, "b") / "lockstep.json").read_text())
    c = json.loads((lockstep(tmp_path, {**doc, "seed": 7}, 1.0, "c") / "lockstep.json").read_text())
    assert a["digests"] == b["digests"] and a["digests"]["relay"]["messages"] > 10
    assert c["digests"]["relay"] != a["digests"]["relay"]
    assert c["digests"]["camera"] == a["digests"]["camera"]  # the camera's schedule does not depend on the seed
    assert a["virtual_s"] == pytest.approx(1.0) and a["real_time_factor"] > 0
    assert a["latency"]["relay"] == {"lognormal": {"median_ms": 20.0, "sigma": 0.8}}
    assert a["latency"]["detector"] == {"fixed_ms": 0.0}


def test_a_lockstep_run_folder_has_what_a_supervised_one_has(tmp_path: Path) -> None:
    run = lockstep(tmp_path, chain(relay_ms=5, detector_ms=30), seconds=0.5)
    for name in ("graph.yaml", "run.json", "summary.json", "profile.json", "trace.json", "lockstep.json"):
        assert (run / name).exists(), name
    summary = json.loads((run / "summary.json").read_text())
    assert summary["mode"] == "lockstep" and summary["stop_reason"] == "duration"
    prof = json.loads((run / "profile.json").read_text())["stages"]
    assert prof["camera"]["achieved_hz"] == pytest.approx(30, rel=0.01)
    assert prof["relay"]["latency_ms"]["p50"] == pytest.approx(5.0) and prof["relay"]["latency_model"] == "fixed_ms"


def test_results_of_fresh_instances_per_episode_merge_counts_and_drop_what_cannot_be_summed() -> None:
    docs = [{"stage": "vlm", "fields": {"n": 2, "by": {"a": 1}, "p50": 10.0, "name": "x"}, "warnings": ["w"]},
            {"stage": "vlm", "fields": {"n": 3, "by": {"a": 1, "b": 2}, "p50": 12.0, "name": "x"}, "warnings": ["w"]}]
    out = merge_docs(docs)
    assert out["fields"] == {"n": 5, "by": {"a": 2, "b": 2}, "p50": None, "name": "x"}
    assert out["warnings"] == ["w"]


@pytest.mark.parametrize("how", ["raise", "exit"])
def test_a_failing_step_ends_the_run_with_its_figures_written_and_nothing_left(tmp_path: Path, how: str) -> None:
    """A step that raises, or a stage process that dies (its exit is seen by the coordinator): the run
    stops with one line naming the stage, writes what it measured, leaves no process (the segments:
    the suite's fixture)."""
    import subprocess
    import sys

    from tests.pipeline.graphs import write_graph
    from tests.pipeline.harness import processes_mentioning

    doc = chain(relay_ms=5, detector_ms=10)
    doc["stages"]["relay"]["impl"] = "stages.toy.faults:FailAfter"
    doc["stages"]["relay"]["params"] = {"steps": 5, "how": how}
    path = write_graph(tmp_path, {**doc, "clock": "lockstep"})
    done = subprocess.run([sys.executable, "-m", "pipeline", "run", path, "--duration", "2", "--out",
                           str(tmp_path / "run")], capture_output=True, text=True, timeout=120)
    assert done.returncode == 1, done.stdout + done.stderr
    why = ("RuntimeError: FailAfter: failing on purpose at step 6" if how == "raise"
           else "its process exited (code 3); its log: ")
    assert f"error: the run stopped early: stage relay: {why}" in done.stderr, done.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["gave_up"] == "relay" and summary["mode"] == "lockstep"
    assert json.loads((tmp_path / "run" / "profile.json").read_text())["stages"]["relay"]["steps"] == 5
    assert processes_mentioning(str(tmp_path / "run")) == []


def test_stage_processes_under_the_coordinator_give_the_single_process_result(tmp_path: Path) -> None:
    """The check of deliverable 1: the multiprocess ordering is the schedule's, not the OS's. A measured
    stage (its wall time is its latency) is left out: wall times differ between any two runs."""
    doc = chain(relay_ms=0, detector_ms=30)
    doc["stages"]["relay"]["latency"] = {"lognormal": {"median_ms": 20, "sigma": 0.8}}
    one = lockstep(tmp_path, doc, 1.0, "one", in_process=True)
    many = lockstep(tmp_path, doc, 1.0, "many", in_process=False)
    a, b = (json.loads((r / "lockstep.json").read_text()) for r in (one, many))
    assert a["digests"] == b["digests"] and a["digests"]["detector"]["messages"] > 3
    assert a["virtual_s"] == b["virtual_s"]
    for stage in ("camera", "relay", "detector"):
        strip = [{k: e[k] for k in ("ts", "dur")} | {k: v for k, v in e["args"].items() if k != "wall_ms"}
                 for e in spans(one, stage)]
        assert strip == [{k: e[k] for k in ("ts", "dur")} | {k: v for k, v in e["args"].items() if k != "wall_ms"}
                         for e in spans(many, stage)], stage
    logs = sorted(p.name for p in (many / "logs").iterdir())
    assert logs == ["camera.lockstep.log", "detector.lockstep.log", "relay.lockstep.log"]


def test_latency_from_a_run_replays_every_stage_the_graphs_models_included(tmp_path: Path) -> None:
    from pipeline.checks import resolve_graph
    from pipeline.lockstep_run import latency_models

    (tmp_path / "latencies.json").write_text(json.dumps({"camera": [2.0], "relay": [7.0], "detector": [40.0]}))
    graph, impls = resolve_graph(parse_graph({**chain(relay_ms=5, detector_ms=10), "clock": "lockstep"}, "<t>"), "<t>")
    models = latency_models(graph, impls, str(tmp_path))
    assert {n: m.spec.model_name for n, m in models.items()} == dict.fromkeys(("camera", "relay", "detector"),
                                                                              "empirical")
    assert models["detector"].draw_ns(0, 0, 0) == 40 * MS
    assert latency_models(graph, impls, None)["detector"].draw_ns(0, 0, 0) == 10 * MS
