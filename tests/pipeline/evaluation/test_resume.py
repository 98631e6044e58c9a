"""Planning and resuming on stand-in runs (a script in place of `pipeline run`: no supervisor):
finished episodes are skipped, a graph hash or seed change reruns, Ctrl-C or SIGTERM leaves a folder a
rerun completes with the table an uninterrupted eval gives."""

from __future__ import annotations

import json
import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from pipeline.errors import UserError
from pipeline.evaluation import execute
from pipeline.evaluation.execute import Pending, chunks, run_plan
from pipeline.evaluation.plan import AgentSpec, parse_agent, plan_cell
from pipeline.evaluation.records import SUPERSEDED, read_eval
from pipeline.evaluation.table import build_table
from pipeline.interrupt import sigterm_as_interrupt
from tests.pipeline.evaluation.builders import cell, graph_file, refs

# Stands in for `pipeline run`: finishes its episodes one by one (success on even indices), each
# row in the stage records as it goes; on SIGTERM it stops, joins the rows and exits 0 as the
# supervisor does. SIGINT is ignored, as in a run an eval started from a background job starts.
FAKE_RUN = """
import json, signal, sys, time
from pathlib import Path
run, delay, ids = Path(sys.argv[1]), float(sys.argv[2]), sys.argv[3:]
stop = []
signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
rec = run / "records" / "episodes"
rec.mkdir(parents=True, exist_ok=True)
rows = []
for k, eid in enumerate(ids):
    time.sleep(delay)
    if stop:
        break
    i = int(eid.split("-")[1])
    r = {"episode_id": eid, "scene_id": "rtnav/gen-1", "success": i % 2 == 0,
         "sct": 0.5 * (i % 2 == 0), "spl": 0.4, "object_category": "bed", "completion_s": 10.0 * i,
         "end_reason": "stop: found"}
    rows.append(r)
    with open(rec / "sim.jsonl", "a") as f:
        f.write(json.dumps({"key": k, **r}) + "\\n")
(run / "episodes.jsonl").write_text("".join(json.dumps(r) + "\\n" for r in rows))
"""


@pytest.fixture
def fake_run(monkeypatch: pytest.MonkeyPatch) -> dict[str, float]:
    opts = {"delay": 0.0}
    monkeypatch.setattr(Pending, "command", lambda self: [sys.executable, "-c", FAKE_RUN, str(self.run_dir),
                                                          str(opts["delay"]), *(e.episode_id for e in self.episodes)])
    monkeypatch.setattr(execute, "POLL_S", 0.05)
    return opts


def _table(out: Path) -> dict:
    return build_table(read_eval(out), seed=0)["agents"]


def test_finished_episodes_are_skipped(tmp_path: Path, fake_run: dict) -> None:
    said: list[str] = []
    c = cell(tmp_path, episodes=refs(5))
    assert run_plan([c], workers=2, chunk=2, say=said.append, live=False) == []
    markers = sorted(p.name for p in c.folder.glob("*.json"))
    assert markers == ["r0000.json", "r0002.json", "r0004.json"]
    assert {json.loads((c.folder / m).read_text())["state"] for m in markers} == {"done"}
    assert _table(tmp_path)["a"]["real"]["episodes"] == 5
    said.clear()
    assert run_plan([cell(tmp_path, episodes=refs(5))], workers=2, chunk=2, say=said.append, live=False) == []
    assert said == ["a real: 5 of 5 episodes already finished (graph hash h1, seed None): skipped"]
    assert sorted(p.name for p in c.folder.glob("*.json")) == markers  # nothing ran again
    # two more episodes planned: only they run
    assert run_plan([cell(tmp_path, episodes=refs(7))], workers=1, chunk=4, say=said.append, live=False) == []
    assert sorted(p.name for p in c.folder.glob("*.json")) == [*markers, "r0005.json"]


def test_graph_hash_or_seed_change_reruns(tmp_path: Path, fake_run: dict) -> None:
    run_plan([cell(tmp_path, episodes=refs(2))], workers=1, chunk=1, say=lambda s: None, live=False)
    said: list[str] = []
    c = cell(tmp_path, episodes=refs(2), graph_hash="h2")
    run_plan([c], workers=1, chunk=1, say=said.append, live=False)
    assert said[0].startswith("a real: 2 episodes finished with another graph or seed (not hash h2, seed None)")
    assert sorted(p.name for p in (c.folder / SUPERSEDED).glob("*.json")) == ["r0000.json", "r0001.json"]
    assert {json.loads(p.read_text())["graph_hash"] for p in c.folder.glob("*.json")} == {"h2"}
    said.clear()
    run_plan([cell(tmp_path, episodes=refs(2), graph_hash="h2", seed=4)], workers=1, chunk=1, say=said.append,
             live=False)
    assert "another graph or seed" in said[0]


def _ctrl_c(*_: object) -> None:
    raise KeyboardInterrupt


def _kill(*_: object) -> None:
    os.kill(os.getpid(), signal.SIGTERM)  # as `kill PID` from a script


@pytest.mark.parametrize("interrupt", [_ctrl_c, _kill], ids=["ctrl-c", "sigterm"])
def test_interrupt_then_rerun_gives_the_uninterrupted_table(tmp_path: Path, fake_run: dict,
                                                            interrupt: Callable[..., None]) -> None:
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    run_plan([cell(whole, episodes=refs(4))], workers=1, chunk=4, say=lambda s: None, live=False)
    fake_run["delay"] = 0.3
    old = signal.signal(signal.SIGALRM, interrupt)
    signal.setitimer(signal.ITIMER_REAL, 1.0)  # mid-run: after 2 or 3 of its 4 episodes
    try:
        with pytest.raises(KeyboardInterrupt), sigterm_as_interrupt():  # as the eval command wraps it
            run_plan([cell(cut, episodes=refs(4))], workers=1, chunk=4, say=lambda s: None, live=False)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    marker = json.loads((cut / "a" / "real" / "r0000.json").read_text())
    assert marker["state"] == "interrupted" and 0 < len(marker["missing"]) < 4
    fake_run["delay"] = 0.0
    said: list[str] = []
    run_plan([cell(cut, episodes=refs(4))], workers=1, chunk=4, say=said.append, live=False)
    assert said == [f"a real: {4 - len(marker['missing'])} of 4 episodes already finished (graph hash h1, seed "
                    "None): skipped"]
    assert _table(cut) == _table(whole)


def _not_taken(*_: object) -> None:
    raise AssertionError("SIGTERM reached the test's handler: the eval command did not take it")


def test_the_eval_command_stops_on_sigterm_and_its_rerun_completes(tmp_path: Path, fake_run: dict,
                                                                    capsys: pytest.CaptureFixture[str],
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    from pipeline.cli import main
    from pipeline.evaluation import plan

    episodes = tmp_path / "e.json.gz"
    episodes.write_bytes(b"")  # read by the stand-in below, not by the simulator
    monkeypatch.setattr(plan, "read_refs", lambda path: refs(8))
    argv = ["eval", "--agent", f"a={graph_file(tmp_path)}", "--episodes", str(episodes), "--modes", "real",
            "--clock", "lockstep", "--limit", "4", "--chunk", "4", "--out", str(tmp_path / "ev")]
    fake_run["delay"] = 0.3
    first_row = tmp_path / "ev" / "a" / "real" / "r0000" / "records" / "episodes" / "sim.jsonl"

    def kill_once_running(*_: object) -> None:  # mid-run (an episode finished), as `kill PID` from a script
        if first_row.exists():
            signal.setitimer(signal.ITIMER_REAL, 0)
            os.kill(os.getpid(), signal.SIGTERM)
    old = {signal.SIGALRM: signal.signal(signal.SIGALRM, kill_once_running),
           signal.SIGTERM: signal.signal(signal.SIGTERM, _not_taken)}
    signal.setitimer(signal.ITIMER_REAL, 0.05, 0.05)
    try:
        assert main(argv) == 130
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        for sig, handler in old.items():
            signal.signal(sig, handler)
    assert "interrupted: rerun the same command" in capsys.readouterr().err
    marker = json.loads((tmp_path / "ev" / "a" / "real" / "r0000.json").read_text())
    assert marker["state"] == "interrupted" and 0 < len(marker["missing"]) < 4
    fake_run["delay"] = 0.0
    assert main(argv) == 0
    rows = [json.loads(r)["episode_id"] for f in sorted((tmp_path / "ev" / "a" / "real").glob("r*/episodes.jsonl"))
            for r in f.read_text().splitlines()]
    assert sorted(rows) == ["0-0", "0-2", "0-4", "0-6"]  # each once: the finished kept, the rest run


def test_a_run_is_told_its_window() -> None:
    c = cell(Path("/tmp/e"), episodes=[refs(9)[i] for i in (3, 5, 7)], stride=2)
    p = Pending(c, c.episodes, "r0003")
    cmd = p.command()
    assert cmd[cmd.index("--clock") + 1] == "real" and cmd[cmd.index("--out") + 1] == "/tmp/e/a/real/r0003"
    sets = [cmd[i + 1] for i, a in enumerate(cmd) if a == "--set"]
    assert sets == ["stages.sim.params.episodes=e.json.gz", "stages.sim.params.first=3", "stages.sim.params.stride=2",
                    "stages.sim.params.limit=3"]
    assert [[e.index for e in g] for g in chunks([refs(9)[i] for i in (1, 3, 5, 7)], 2, 2)] == [[1, 3], [5, 7]]
    assert [[e.index for e in g] for g in chunks([refs(9)[i] for i in (1, 5, 7)], 2, 4)] == [[1], [5, 7]]


def test_plan_and_its_graph_hash(tmp_path: Path) -> None:
    g = str(graph_file(tmp_path))
    agent = AgentSpec("a", g)

    def plan(mode: str = "real", sets: tuple[str, ...] = (), seed: int | None = None, first: int | None = None,
             limit: int | None = None):
        return plan_cell(agent, mode, "wall", "e.json.gz", list(sets), seed, first, limit, tmp_path, refs(10))
    base = plan()
    assert [e.index for e in base.episodes] == [0, 2, 4, 6, 8]  # the graph's stride
    assert [e.index for e in plan(first=3, limit=2).episodes] == [3, 5]
    assert plan(first=3, limit=2).graph_hash == base.graph_hash  # the window is not the graph
    assert plan("sync").graph_hash != base.graph_hash and plan("sync").clock == "sync"
    assert plan(sets=("stages.sim.params.seed=1",)).graph_hash != base.graph_hash
    seeded = plan(seed=5)
    assert seeded.graph_hash != base.graph_hash
    assert [s for s in seeded.sets if "seed" in s] == ["stages.sim.params.seed=5", "stages.sim.params.noise.seed=5"]
    assert plan_cell(agent, "real", "lockstep", "e.json.gz", [], None, None, None, tmp_path, refs(3)).clock == \
        "lockstep"


def test_agent_specs(tmp_path: Path) -> None:
    g = str(graph_file(tmp_path))
    assert parse_agent(f"rtnav:real={g}") == AgentSpec("rtnav", g, ("real",))
    assert parse_agent(f"seq={g}").modes is None
    for bad, msg in ((f"rtnav:fast={g}", "expected modes from sync, real"), ("x=nope.yaml", "no such graph file"),
                     (g, "expected NAME=GRAPH")):
        with pytest.raises(UserError, match=msg):
            parse_agent(bad)


def test_consecutive_sync_cells_share_the_workers(tmp_path: Path, fake_run: dict) -> None:
    """The second cell's run starts while the first cell's last is still running (a worker free),
    where a wall-clock real cell waits for its turn alone."""
    fake_run["delay"] = 1.0
    a, b = cell(tmp_path, "a", "sync", episodes=refs(1)), cell(tmp_path, "b", "sync", episodes=refs(1))
    assert run_plan([a, b], workers=2, chunk=1, say=lambda s: None, live=False) == []
    ma, mb = (json.loads((c.folder / "r0000.json").read_text()) for c in (a, b))
    assert mb["started"] < ma["ended"]
    fake_run["delay"] = 0.3
    r, s = cell(tmp_path, "r", "real", episodes=refs(1)), cell(tmp_path, "s", "sync", episodes=refs(1))
    assert run_plan([r, s], workers=2, chunk=1, say=lambda s: None, live=False) == []
    mr, ms = (json.loads((c.folder / "r0000.json").read_text()) for c in (r, s))
    assert ms["started"] >= mr["ended"]
