"""Generated episodes round-trip, spread like HM3D's, and the oracle solves them (offline)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import UserError
from stages.oracle.controller import OracleController
from stages.sim.episodes import read_episodes, write_split
from stages.sim.metrics import aggregate
from stages.sim.render import CameraConfig
from stages.sim.scenes import cached_scene, navgrid_of
from stages.sim.simulator import Simulator
from tools.generate_episodes import TARGETS, generate


@pytest.fixture(scope="module")
def episodes():
    return generate(seed=5, scenes=2, per_scene=6)


def test_generation_round_trips_and_spreads(tmp_path: Path, episodes) -> None:
    path = write_split(tmp_path, "val_mini", episodes, list(TARGETS))
    assert read_episodes(path) == episodes
    d = np.array([e.geodesic_distance for e in episodes])
    assert (d >= 1.5).all() and (d <= 20).all()
    assert np.mean((d >= 2) & (d <= 15)) >= 0.7
    assert {e.object_category for e in episodes} <= set(TARGETS)


def run_oracle(sim: Simulator) -> None:
    ctl = OracleController(sim.shortest, sim.limits.v_max, sim.limits.w_max)
    while not sim.done:
        cmd = ctl.command(sim.pose)
        if cmd is None:
            sim.stop()
            break
        sim.apply(cmd)


def test_oracle_solves_every_episode(episodes) -> None:
    results = []
    for e in episodes:
        scene = cached_scene(e.scene_id)
        sim = Simulator(scene, navgrid_of(scene), CameraConfig(32, 24))
        sim.reset(e)
        assert sim.d0 == pytest.approx(e.geodesic_distance, abs=1e-3)
        run_oracle(sim)
        m = sim.score(sim.sim_time)
        assert m.idle_s + m.drive_s + m.turn_s == pytest.approx(sim.sim_time, abs=0.01)
        assert m.idle_s - 0.01 <= m.stationary_s < sim.sim_time  # every idle step, and no moving one, is still
        assert m.drive_s > 0 and m.drive_s >= m.path_m / sim.limits.v_max - 0.05  # never faster than 0.25 m/s
        results.append(m)
    agg = aggregate(results)
    assert agg["success_rate"] == 1.0
    assert agg["spl"] >= 0.95 and agg["sct_turn_aware"] >= 0.9, agg
    assert all(r.collisions == 0 for r in results)


def test_bad_episodes_are_refused(episodes) -> None:
    e = episodes[0]
    scene = cached_scene(e.scene_id)
    sim = Simulator(scene, navgrid_of(scene), CameraConfig(32, 24))
    wall = type(e)(**{**e.__dict__, "start_position": [0.0, 0.0, 0.0]})  # the apartment's corner: a wall
    with pytest.raises(UserError, match="inside an obstacle"):
        sim.reset(wall)
    absent = type(e)(**{**e.__dict__, "object_category": "piano", "goals": []})
    with pytest.raises(UserError, match="goal category 'piano' is absent"):
        sim.reset(absent)
