"""The sim stage on plain messages: the command watchdog, the episode budgets and the end reasons."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline.stage import received
from stages.common import messages as m
from stages.common.robot import wrap
from stages.sim.episodes import write_split
from stages.sim.stage import SimStage
from tools.generate_episodes import TARGETS, generate


@pytest.fixture(scope="module")
def episode_file(tmp_path_factory: pytest.TempPathFactory) -> str:
    out = tmp_path_factory.mktemp("episodes")
    return str(write_split(out, "val_mini", generate(seed=9, scenes=1, per_scene=2), list(TARGETS)))


def cmd(step: int, v: float = 0.25, w: float = 0.0, action: str | None = None, reason: str = "", age_s: float = 0.0,
        index: int = 0):
    msg = received({"cmd": np.array([v, w, 0.0])}, m.CmdMeta(step=step, index=index, action=action, reason=reason))
    msg.write_ns -= int(age_s * 1e9)
    return msg


def sim(episode_file: str, tmp_path: Path, clock: str = "real", **params) -> SimStage:
    return SimStage.for_test({"episodes": episode_file, "width": 32, "height": 24, **params}, {"P": 256},
                             clock=clock, rate_hz=30, run_dir=tmp_path)


def test_a_stale_velocity_command_stops_the_robot(episode_file: str, tmp_path: Path) -> None:
    s = sim(episode_file, tmp_path, cmd_timeout_s=0.5)
    s.step({"cmd": None})
    s.step({"cmd": cmd(1, w=0.5)})  # fresh: applied
    yaw = s.sim.pose.yaw
    time.sleep(0.04)
    s.step({"cmd": None})
    assert s.sim.pose.yaw != yaw and not s.stale_cmd
    s.cmd_ns -= int(1e9)  # the nav stage went silent a second ago
    yaw = s.sim.pose.yaw
    time.sleep(0.04)
    s.step({"cmd": None})
    assert s.stale_cmd and s.sim.pose.yaw == yaw  # held still, not turning blind


def test_stop_with_a_reason_and_a_sync_budget_of_actions(episode_file: str, tmp_path: Path) -> None:
    s = sim(episode_file, tmp_path)
    s.step({"cmd": None})
    s.step({"cmd": cmd(1, action="STOP", reason="explored")})
    assert s.results[-1].end_reason == "stop: explored" and not s.results[-1].success
    s = sim(episode_file, tmp_path / "b", clock="sync", max_actions=3)
    s.step({"cmd": None})
    s.step({"cmd": cmd(1, w=0.5)})  # a velocity command: one 1/30 s step, not an action of the budget
    for k in range(2, 5):
        s.step({"cmd": cmd(k, action="TURN_LEFT")})
    assert s.results[-1].end_reason == "timeout" and s.index == 1  # three actions and the episode is over
    rows = [r for t, r in s.ctx.rows if t == "episodes"]
    assert [r["key"] for r in rows] == [0] and rows[0]["end_reason"] == "timeout"
    assert rows[0]["actions"] is None  # it also drove by velocity: its actions say nothing of its steps


def test_a_velocity_agent_has_no_action_count_and_its_stop_is_none(episode_file: str, tmp_path: Path) -> None:
    s = sim(episode_file, tmp_path)
    s.step({"cmd": None})
    s.step({"cmd": cmd(1, w=0.5)})
    s.step({"cmd": cmd(2, action="STOP", reason="found")})
    s.step({"cmd": None})
    s.step({"cmd": cmd(3, action="TURN_LEFT", index=1)})  # the next episode: discrete actions only
    s.step({"cmd": cmd(4, action="STOP", reason="found", index=1)})
    rows = [r for t, r in s.ctx.rows if t == "episodes"]
    assert [r["actions"] for r in rows] == [None, 2]


def test_a_real_episode_times_out_on_its_budget(episode_file: str, tmp_path: Path) -> None:
    s = sim(episode_file, tmp_path, max_episode_s=0.1)
    s.step({"cmd": None})
    time.sleep(0.15)  # the world's clock runs while nobody commands: 0.15 s > the 0.1 s budget
    s.step({"cmd": None})
    assert s.results[-1].end_reason == "timeout"


def test_first_and_stride_pick_a_spread_of_episodes(tmp_path_factory: pytest.TempPathFactory, tmp_path: Path) -> None:
    out = tmp_path_factory.mktemp("spread")
    path = str(write_split(out, "val", generate(seed=9, scenes=2, per_scene=3), list(TARGETS)))
    every = [e.episode_id for e in sim(path, tmp_path).episodes]
    assert len(every) == 6
    assert [e.episode_id for e in sim(path, tmp_path, first=1, stride=3).episodes] == every[1::3]
    assert [e.episode_id for e in sim(path, tmp_path, stride=2, limit=2).episodes] == every[0:4:2]


def test_the_state_says_while_a_discrete_action_is_carried_out(episode_file: str, tmp_path: Path) -> None:
    s = sim(episode_file, tmp_path)
    s.step({"cmd": None})
    yaw = s.sim.pose.yaw
    out = s.step({"cmd": cmd(1, action="TURN_LEFT")})
    assert out["state"].meta.acting and out["state"].meta.cmd_step == 1
    for _ in range(40):  # 30 deg at 30 deg/s: a second of ticks
        time.sleep(1 / 30)
        out = s.step({"cmd": None}) or out
    assert not out["state"].meta.acting and out["state"].meta.cmd_step == 1
    assert math.degrees(wrap(s.sim.pose.yaw - yaw)) == pytest.approx(30.0, abs=0.1)
