"""The real supervisor: rates, restarts, kill -9 of a stage and of the supervisor, swap, shutdown."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline.control import request
from shm import Slot, list_objects, sweep_stale
from shm.liveness import process_start_time
from tests.pipeline.graphs import toy_chain
from tests.pipeline.harness import Pipeline, processes_mentioning, step_starts_ms, wait_until


@pytest.fixture
def pipelines():
    started: list[Pipeline] = []
    yield started
    for p in started:
        p.kill()
        assert processes_mentioning(str(p.run_dir)) == [], "stage processes outlived the test"


def test_toy_graph_keeps_its_rates(tmp_path: Path, pipelines: list[Pipeline]) -> None:
    p = Pipeline(tmp_path, toy_chain(camera_hz=30, detector_hz=5, work_ms=20), duration=4)
    pipelines.append(p)
    assert p.wait_exit() == 0, p.output
    prof = p.profile()["stages"]
    # The timer is drift free: every period is either a step or a counted missed tick, so steps plus
    # missed ticks over the steps' span is the target rate whatever the load (5% for the span's ends).
    # Achieved rates may sag on a busy 2-core machine; half the target would mean the timer is broken.
    for name, hz in (("camera", 30), ("detector", 5)):
        s = prof[name]
        accounted = (s["steps"] - 1 + s["missed_ticks"]) / ((s["steps"] - 1) / s["achieved_hz"])
        assert accounted == pytest.approx(hz, rel=0.05), s
        assert hz / 2 <= s["achieved_hz"] <= hz * 1.02, s
    assert prof["relay"]["steps"] >= 0.9 * prof["camera"]["steps"]  # triggered by each frame
    # Medians of the gaps are the writers' periods: a few late frames do not move them.
    assert prof["relay"]["blind_gap_ms"]["p50"] == pytest.approx(33.3, abs=8)
    assert prof["detector"]["blind_gap_ms"]["p50"] == pytest.approx(200, abs=40)
    assert all(s["restarts"] == 0 for s in prof.values())
    for f in ("graph.yaml", "trace.json", "profile.json", "summary.json", "run.json"):
        assert (p.run_dir / f).exists(), f
    assert not (p.run_dir / "control.sock").exists()
    assert list_objects(f"rtnav.{p.run_id}.") == []
    assert "camera" in p.output and "achieved Hz" in p.output  # the profile table


def test_kill_9_of_a_stage_restarts_it_and_the_others_keep_running(tmp_path: Path,
                                                                      pipelines: list[Pipeline]) -> None:
    doc = toy_chain(camera_hz=30, detector_hz=5, work_ms=10)
    doc["stages"]["relay"]["restart"] = {"policy": "on-failure", "max": 2, "backoff_s": 0.1}
    p = Pipeline(tmp_path, doc, duration=None)
    pipelines.append(p)
    p.wait_running()
    # killed once its first spans reached the supervisor (they are flushed every 0.2 s), so its
    # profile holds both lives and the gap between them
    st = wait_until(lambda: (s := p.status())["stages"]["relay"]["achieved_hz"] and s, timeout=20)
    old_pid = st["stages"]["relay"]["pid"]
    camera_pid = st["stages"]["camera"]["pid"]
    os.kill(old_pid, signal.SIGKILL)
    st = wait_until(lambda: (s := p.status()["stages"])["relay"]["restarts"] == 1
                    and s["relay"]["state"] == "running" and s, timeout=20)
    assert st["relay"]["pid"] != old_pid, st
    assert st["camera"]["pid"] == camera_pid and st["camera"]["state"] == "running"
    wait_until(lambda: (s := p.status()["stages"])["relay"]["achieved_hz"] and s["relay"]["achieved_hz"] > 20,
               timeout=20)  # the new relay keeps up with the camera again
    request(p.run_dir, {"cmd": "stop"})
    assert p.wait_exit() == 0, p.output
    prof = p.profile()["stages"]
    assert prof["relay"]["restarts"] == 1 and prof["camera"]["restarts"] == 0
    # The camera never paused while the relay was dead: its longest interval between steps is far
    # shorter than the relay's blind gap, which spans the restart (a process start with its imports,
    # over a second here, plus the 0.1 s backoff; 0.5 s leaves a busy machine's scheduler a margin).
    starts = step_starts_ms(p.run_dir, "camera")
    camera_max_interval = float(np.diff(starts).max())
    assert camera_max_interval < 500, camera_max_interval
    assert prof["relay"]["blind_gap_ms"]["max"] > 2 * camera_max_interval, prof["relay"]["blind_gap_ms"]
    assert prof["detector"]["steps"] > 0


def test_failing_stage_restarts_by_policy_then_ends_alone(tmp_path: Path, pipelines: list[Pipeline]) -> None:
    doc = toy_chain(camera_hz=30, detector_hz=5, work_ms=5)
    doc["stages"]["relay"]["impl"] = "stages.toy:FailAfter"
    doc["stages"]["relay"]["params"] = {"steps": 5}
    doc["stages"]["relay"]["restart"] = {"policy": "on-failure", "max": 2, "backoff_s": 0.05}
    p = Pipeline(tmp_path, doc, duration=6)
    pipelines.append(p)
    assert p.wait_exit() == 0, p.output
    prof = p.profile()["stages"]
    assert prof["relay"]["restarts"] == 2
    assert prof["relay"]["ended"].startswith("failed (RuntimeError: FailAfter: failing on purpose")
    assert prof["camera"]["ended"] is None or prof["camera"]["ended"] == "stopped"
    assert prof["camera"]["achieved_hz"] > 20
    assert "stage relay: failed" in p.output
    assert (p.run_dir / "logs" / "relay.0.log").read_text().count("Traceback") == 1


def test_a_stage_the_graph_cannot_lose_stops_the_run_when_it_gives_up(tmp_path: Path,
                                                                     pipelines: list[Pipeline]) -> None:
    doc = toy_chain(camera_hz=30, detector_hz=5, work_ms=5)
    doc["stages"]["relay"]["impl"] = "stages.toy:FailAfter"
    doc["stages"]["relay"]["params"] = {"steps": 5}
    doc["stages"]["relay"]["restart"] = {"policy": "on-failure", "max": 1, "backoff_s": 0.05, "on_give_up": "stop"}
    p = Pipeline(tmp_path, doc, duration=30)
    pipelines.append(p)
    assert p.wait_exit() == 1, p.output
    summary = json.loads((p.run_dir / "summary.json").read_text())
    assert summary["gave_up"] == "relay" and summary["duration_s"] < 20, summary
    assert summary["stop_reason"].startswith("stage relay failed for good after 1 restarts: RuntimeError")
    assert "stage relay failed for good (restart.on_give_up: stop)" in p.output
    assert (p.run_dir / "profile.json").exists()  # what was measured is written


def test_swap_keeps_the_output_ordered_and_whole(tmp_path: Path, pipelines: list[Pipeline]) -> None:
    p = Pipeline(tmp_path, toy_chain(camera_hz=30, detector_hz=5, work_ms=5), duration=None)
    pipelines.append(p)
    p.wait_running()
    reader = Slot.attach(p.run_id, "relayed")
    import threading

    result: dict = {}
    t = threading.Thread(target=lambda: result.update(request(p.run_dir, {"cmd": "swap", "stage": "relay",
                                                                          "impl": "stages.toy:TaggedPassThrough"},
                                                              timeout=60)))
    t.start()
    seen, last, tagged_at, bad = [], 0, None, 0
    end = time.monotonic() + 30
    while (t.is_alive() or len(seen) < 40 or tagged_at is None) and time.monotonic() < end:
        if not reader.wait(last, 0.2):
            continue
        m = reader.read(newer_than=last)
        if m is None:
            continue
        words = m.arrays["rgb"].reshape(-1)
        if not np.array_equal(words[:8], words[-8:]):
            bad += 1
        if m.seq <= last:
            bad += 1
        last = m.seq
        seen.append(m.seq)
        if tagged_at is None and m.meta.get("tagged"):
            tagged_at = len(seen)
    t.join(10)
    reader.close()
    assert result.get("ok"), result
    assert bad == 0
    assert tagged_at is not None and tagged_at > 1, "the new implementation's output never arrived"
    assert result["gap_ms"] is not None and result["gap_ms"] < 500, result
    st = p.status()["stages"]["relay"]
    assert st["impl"] == "stages.toy:TaggedPassThrough" and st["restarts"] == 0
    request(p.run_dir, {"cmd": "stop"})
    assert p.wait_exit() == 0
    assert p.profile()["stages"]["relay"]["swaps"][0]["impl"] == "stages.toy:TaggedPassThrough"


def test_sigterm_shuts_down_within_2s_and_unlinks_everything(tmp_path: Path, pipelines: list[Pipeline]) -> None:
    doc = toy_chain(camera_hz=30, detector_hz=5, work_ms=400)  # a stage busy in a long step
    doc["stages"]["detector"]["budget_ms"] = 500
    p = Pipeline(tmp_path, doc, duration=None)
    pipelines.append(p)
    p.wait_running()
    run_id = p.run_id
    assert list_objects(f"rtnav.{run_id}.")
    t0 = time.monotonic()
    p.proc.send_signal(signal.SIGTERM)
    # The stages are told to stop, and SIGKILLed after STOP_GRACE_S (1.5 s): all gone within 2 s by
    # design; the bound adds 0.5 s for a loaded machine to reap them and for this poll.
    # (the supervisor's own command line names the run folder too: it lives on to write the results)
    wait_until(lambda: not [q for q in processes_mentioning(str(p.run_dir)) if q != p.proc.pid], timeout=10)
    assert time.monotonic() - t0 < 2.5
    assert p.wait_exit() == 0, p.output  # (then the results and plots are written)
    assert list_objects(f"rtnav.{run_id}.") == []
    assert processes_mentioning(str(p.run_dir)) == []


def test_supervisor_killed_stages_exit_and_next_start_sweeps(tmp_path: Path, pipelines: list[Pipeline]) -> None:
    p = Pipeline(tmp_path, toy_chain(work_ms=5), duration=None)
    pipelines.append(p)
    st = p.wait_running()
    pids = [s["pid"] for s in st["stages"].values()]
    run_id = p.run_id
    p.proc.kill()
    p.proc.communicate()
    t0 = time.monotonic()

    def alive() -> bool:  # a process mid-exit has lost its command line before it is a zombie
        return bool(processes_mentioning(str(p.run_dir))) or any(process_start_time(pid) is not None for pid in pids)

    while alive() and time.monotonic() - t0 < 5:
        time.sleep(0.05)
    assert processes_mentioning(str(p.run_dir)) == [], "stages outlived their supervisor"
    assert all(process_start_time(pid) is None for pid in pids)  # gone or a zombie
    # The parent-death signal kills them at once; the 2 s claim is the loop's parent check, the
    # bound adds 0.5 s for a loaded machine.
    assert time.monotonic() - t0 < 2.5
    left = list_objects(f"rtnav.{run_id}.")
    assert left, "a SIGKILLed supervisor cannot unlink: its segments must still be there to sweep"
    sweep_stale(f"rtnav.{run_id}.")  # what the next start does first
    assert list_objects(f"rtnav.{run_id}.") == []


def test_clock_flag_overrides_the_graph(tmp_path: Path, pipelines: list[Pipeline]) -> None:
    p = Pipeline(tmp_path, toy_chain(work_ms=5), duration=2, clock="sync")
    pipelines.append(p)
    assert p.wait_exit() == 0, p.output
    summary = json.loads((p.run_dir / "summary.json").read_text())
    assert summary["mode"] == "sync"
    assert "clock: sync" in (p.run_dir / "graph.yaml").read_text()


def test_failed_swap_keeps_the_old_process(tmp_path: Path, pipelines: list[Pipeline]) -> None:
    p = Pipeline(tmp_path, toy_chain(work_ms=5), duration=None)
    pipelines.append(p)
    before = p.wait_running()["stages"]["relay"]
    bad = request(p.run_dir, {"cmd": "swap", "stage": "relay", "impl": ":X"}, timeout=30)
    assert not bad["ok"] and "expected 'package.module:Class'" in bad["error"]
    bad = request(p.run_dir, {"cmd": "swap", "stage": "relay", "impl": "pipeline.graph:Graph"}, timeout=60)
    assert not bad["ok"] and "is not a Stage class" in bad["error"], bad
    after = p.status()["stages"]["relay"]
    assert after["pid"] == before["pid"] and after["state"] == "running" and after["restarts"] == 0
    request(p.run_dir, {"cmd": "stop"})
    assert p.wait_exit() == 0


def ring_chain() -> dict:
    """camera -> events (block ring) -> consumer -> out (ring): every frame must arrive exactly once."""
    doc = toy_chain(work_ms=5)
    frame = doc["channels"]["frames"]["arrays"]
    doc["channels"] = {"frames": doc["channels"]["frames"],
                       "events": {"kind": "ring", "depth": 8, "policy": "block", "arrays": frame, "meta_max": 256},
                       "out": {"kind": "ring", "depth": 256, "arrays": frame, "meta_max": 256}}
    doc["stages"] = {
        "camera": {"impl": "stages.toy:FrameSource", "rate_hz": 30, "budget_ms": 10, "writes": {"frames": "events"}},
        "consumer": {"impl": "stages.toy:PassThrough", "trigger": "in", "budget_ms": 10, "reads": {"in": "events"},
                     "writes": {"out": "out"}},
    }
    return doc


def test_swap_of_a_ring_reader_neither_repeats_nor_skips(tmp_path: Path, pipelines: list[Pipeline]) -> None:
    from shm import Ring

    p = Pipeline(tmp_path, ring_chain(), duration=None)
    pipelines.append(p)
    p.wait_running()
    out = Ring.attach(p.run_id, "out")
    frames: list[int] = []
    swapped = request(p.run_dir, {"cmd": "swap", "stage": "consumer", "impl": "stages.toy:WarmupPassThrough"},
                      timeout=60)
    assert swapped["ok"], swapped
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        m = out.read(timeout=0.1)
        if m is not None:
            frames.append(m.meta["frame"])
    while (m := out.read()) is not None:
        frames.append(m.meta["frame"])
    assert out.drops == 0
    out.close()
    assert frames and frames == list(range(frames[0], frames[0] + len(frames))), frames
    request(p.run_dir, {"cmd": "stop"})
    assert p.wait_exit() == 0
    prof = p.profile()["stages"]
    assert prof["camera"]["publish_timeouts"] == 0  # the standby never held the block ring full


def test_no_stage_runs_before_every_stage_is_set_up(tmp_path: Path, pipelines: list[Pipeline]) -> None:
    doc = toy_chain(camera_hz=20, detector_hz=5, work_ms=10)
    doc["stages"]["relay"]["impl"] = "stages.toy:WarmupPassThrough"
    doc["stages"]["relay"]["params"] = {"load_s": 2.0}
    p = Pipeline(tmp_path, doc, duration=4)
    pipelines.append(p)
    assert p.wait_exit() == 0, p.output
    summary = json.loads((p.run_dir / "summary.json").read_text())
    assert summary["startup_s"] >= 2.0, summary
    camera = p.profile()["stages"]["camera"]
    ran_s = summary["duration_s"] - summary["startup_s"]
    assert camera["steps"] <= 20 * ran_s + 5, (camera["steps"], summary)  # the camera waited for the relay


def test_a_swap_before_every_stage_is_set_up_is_refused(tmp_path: Path, pipelines: list[Pipeline]) -> None:
    doc = toy_chain(camera_hz=20, detector_hz=5, work_ms=10)
    doc["stages"]["relay"]["impl"] = "stages.toy:WarmupPassThrough"
    doc["stages"]["relay"]["params"] = {"load_s": 3.0}
    p = Pipeline(tmp_path, doc, duration=None)
    pipelines.append(p)
    wait_until(lambda: (p.run_dir / "control.sock").exists(), timeout=20)
    answer = request(p.run_dir, {"cmd": "swap", "stage": "detector", "impl": "stages.toy:Slow"})
    assert not answer["ok"] and "still starting" in answer["error"], answer
    p.wait_running()
    request(p.run_dir, {"cmd": "stop"})
    assert p.wait_exit() == 0, p.output
