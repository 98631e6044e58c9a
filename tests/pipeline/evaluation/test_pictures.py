"""The top-down episode picture from hand-made run files: the mapper's dump, the episode rows, the
planner's decisions; and an eval cell's pictures gathered from its runs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pipeline.evaluation.pictures import gather_pictures, picture_name, read_episodes, write_episode_pictures
from stages.mapping.episode_map import PathTrack, write_episode_map
from stages.mapping.obstacle_map import MapConfig, ObstacleMap
from tests.pipeline.evaluation.builders import cell, row, write_run


def _map_dump(run: Path, index: int, episode: str) -> None:
    """What the mapper writes at an episode's end: a wall east of the start, explored around it, a path."""
    m = ObstacleMap(MapConfig(size_px=200, origin_xz=(1.0, 2.0)))
    r, c = m.world_to_px(1.0, 2.0)
    m._obstacles[r - 20:r + 20, c + 30] = True
    m._explored[r - 15:r + 15, c - 15:c + 25] = True
    track = PathTrack()
    for k in range(30):
        track.add(np.array([1.0 + 0.02 * k, 2.0 + 0.01 * k, 0.0, 0.0]))
    write_episode_map(run, index, episode, m, track)


def _run(tmp: Path) -> Path:
    c = cell(tmp)
    run = write_run(c, "r0003", [row(3, True, goal_objects=[[2.2, 2.3]], goal_radius_m=0.6),
                                 row(4, False, goal_objects=[[0.0, 0.0], [3.0, 1.0]])])
    rec = run / "records" / "episodes"
    rec.mkdir(parents=True)
    (rec / "sim.jsonl").write_text(json.dumps({"key": 3, "episode_id": "0-3"}) + "\n"
                                   + json.dumps({"key": 4, "episode_id": "0-4"}) + "\n")
    _map_dump(run, 3, "0-3")  # episode 4 has no map (a graph without the mapper): still a picture
    (run / "decisions.jsonl").write_text("\n".join(json.dumps(d) for d in [
        {"index": 3, "kind": "frontier", "frontier": [1.5, 2.2]}, {"index": 3, "kind": "nav", "goal": 1},
        {"index": 3, "kind": "frontier", "frontier": [2.0, 2.4]}, {"index": 3, "kind": "accept", "point": [2.2, 2.3]},
        {"index": 4, "kind": "frontier", "frontier": [0.5, 0.5]}]) + "\n")
    return run


def test_map_dump_and_what_a_picture_reads(tmp_path: Path) -> None:
    run = _run(tmp_path)
    eps = {e.row["episode_id"]: e for e in read_episodes(run)}
    a, b = eps["0-3"], eps["0-4"]
    assert a.index == 3 and a.map is not None and b.index == 4 and b.map is None
    assert [d["frontier"] for d in a.decisions if d["kind"] == "frontier"] == [[1.5, 2.2], [2.0, 2.4]]
    assert [d["frontier"] for d in b.decisions] == [[0.5, 0.5]]
    m = a.map
    x0, x1, z0, z1 = m.extent  # the crop holds the wall (1.5 m east), the explored patch and the path
    assert x0 < 1.0 - 0.7 and x1 > 1.0 + 1.5 and z0 < 2.0 - 0.9 and z1 > 2.0 + 0.9
    assert m.obstacles.sum() == 40 and m.explored.sum() == 30 * 40
    assert m.obstacles.shape == (round((z1 - z0) * 20), round((x1 - x0) * 20))
    assert len(m.path) == 11  # every 3rd pose (0.067 m apart), and the stop
    assert m.path[-1][:2] == pytest.approx([1.58, 2.29]) and m.path[-2][:2] == pytest.approx([1.54, 2.27])


def test_pictures_of_a_run_and_of_a_cell(tmp_path: Path) -> None:
    run = _run(tmp_path)
    paths = write_episode_pictures(run)
    assert [p.name for p in paths] == ["0-3.png", "0-4.png"]
    for p in paths:
        with Image.open(p) as im:
            assert im.size == (600, 600)
        assert p.stat().st_size > 10_000
    with Image.open(paths[0]) as im:  # the map is drawn: dark obstacle and light-blue explored pixels
        px = np.asarray(im.convert("RGB")).reshape(-1, 3)
    assert (px == (38, 38, 38)).all(axis=1).sum() > 20 and (px == (204, 229, 255)).all(axis=1).sum() > 1000
    assert picture_name("a/b c") == "a_b_c.png"
    # the eval's cell: copied from the run; a second run of 0-4 (counted once) and an interrupted run
    # that wrote no pictures (drawn from its files)
    c = cell(tmp_path)
    write_run(c, "r0004", [row(4, True)])
    late = write_run(c, "r0005", [row(5, False)])
    assert gather_pictures(c.folder) == 3
    assert sorted(p.name for p in (c.folder / "episodes").iterdir()) == ["0-3.png", "0-4.png", "0-5.png"]
    assert (c.folder / "episodes" / "0-3.png").read_bytes() == paths[0].read_bytes()
    assert not (late / "episodes").exists()
