"""The episode budget as the seed paper's: at the budget the episode ends with an implicit STOP (a
robot already within the success distance succeeds), end reason `timeout`; in `sync` the budget is
actions, whose steps do not count towards the time limit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.stage import received
from stages.common import messages as m
from stages.sim.episodes import write_split
from stages.sim.kinematics import Command, Pose
from stages.sim.metrics import score_episode
from stages.sim.render import CameraConfig
from stages.sim.simulator import Simulator
from stages.sim.stage import SimStage
from tools.generate_episodes import TARGETS, generate


@pytest.fixture(scope="module")
def episode_file(tmp_path_factory: pytest.TempPathFactory) -> str:
    out = tmp_path_factory.mktemp("episodes")
    return str(write_split(out, "val_mini", generate(seed=9, scenes=1, per_scene=1), list(TARGETS)))


def turn(step: int) -> object:
    return received({"cmd": np.zeros(3)}, m.CmdMeta(step=step, index=0, action="TURN_LEFT"))


def test_a_timeout_is_an_implicit_stop() -> None:
    kw = dict(episode_id="e", scene_id="s", object_category="tv", called_stop=False, success_distance=0.1, d0=2.0,
              path_m=2.5, completion_s=100.0, collisions=0, t_star_turn_aware_s=9.0, end_reason="timeout")
    assert score_episode(dtg_m=0.05, timed_out=True, **kw).success  # within the success distance
    assert not score_episode(dtg_m=0.5, timed_out=True, **kw).success
    assert not score_episode(dtg_m=0.05, **kw).success  # neither stopped nor out of budget: no success


@pytest.mark.parametrize("at_goal", [True, False])
def test_the_action_budget_ends_with_an_implicit_stop(episode_file: str, tmp_path: Path, at_goal: bool) -> None:
    s = SimStage.for_test({"episodes": episode_file, "width": 32, "height": 24, "max_actions": 2}, {"P": 256},
                          clock="sync", rate_hz=30, run_dir=tmp_path)
    s.step({"cmd": None})
    if at_goal:  # put the robot on a view point of its goal: turning in place keeps it there
        vx, _, vz = s.sim.episode.goals[0].view_points[0].position
        s.sim.pose = Pose(vx, vz, 0.0, 0.0)
    s.step({"cmd": turn(1)})
    assert not s.results
    s.step({"cmd": turn(2)})
    (r,) = s.results
    assert r.end_reason == "timeout" and r.success is at_goal and (r.dtg_m <= 0.1) is at_goal
    (row,) = [r for table, r in s.ctx.rows if table == "episodes"]
    assert row["actions"] == 2  # the discrete actions taken: the eval's detections per action


def test_in_sync_the_steps_of_actions_do_not_spend_the_time_limit(episode_file: str, tmp_path: Path) -> None:
    s = SimStage.for_test({"episodes": episode_file, "width": 32, "height": 24}, {"P": 256}, clock="sync",
                          rate_hz=30, run_dir=tmp_path)
    e = s.sim.episode
    sim = Simulator(s.sim.scene, s.sim.grid, CameraConfig(32, 24, 79.0, 0.88, 0.5, 5.0), time_limit_s=1.0,
                    max_actions=3, action_time_counts=False)
    sim.reset(e)
    for _ in range(2):  # two turns of 31 steps (1.03 s each): more sim time than the limit
        for _ in range(31):
            sim.apply(Command(w=0.5), in_action=True)
        sim.count_action()
    assert sim.sim_time > 2.0 and not sim.done
    sim.count_action()
    assert sim.done and sim.end_reason == "timeout"  # the third action
    sim.reset(e)
    for _ in range(31):  # velocity commands spend the time limit
        sim.apply(Command(w=0.5))
    assert sim.done


def test_stationary_time_is_the_papers_idle_a_blocked_push_included(episode_file: str, tmp_path: Path) -> None:
    s = SimStage.for_test({"episodes": episode_file, "width": 32, "height": 24}, {"P": 256}, clock="sync",
                          rate_hz=30, run_dir=tmp_path)
    sim = s.sim
    for cmd in [Command()] * 30 + [Command(w=0.5)] * 30:  # 1 s idle, 1 s turning
        sim.apply(cmd)
    sim.pose = Pose(-100.0, -100.0, 0.0, 0.0)  # off the grid: every forward move is blocked
    for _ in range(30):
        sim.apply(Command(v=0.25))
    m = sim.score(sim.sim_time)
    assert (m.idle_s, m.turn_s, m.drive_s) == pytest.approx((1.0, 1.0, 1.0), abs=1e-6)
    assert m.stationary_s == pytest.approx(2.0, abs=1e-6)  # the idle second and the blocked push
