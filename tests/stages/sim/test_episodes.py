"""Episodes round-trip exactly through habitat-lab's format; bad files get one-line errors."""

from __future__ import annotations

import gzip
from pathlib import Path

import pytest

from pipeline.errors import UserError
from stages.sim.episodes import Episode, Goal, ViewPoint, read_episodes, write_split, yaw_quaternion


def sample() -> list[Episode]:
    goal = Goal([1.0, 0.0, 2.0], 7, "sofa_3", "couch", "r1", "living room",
                [ViewPoint([1.0, 0.0, 1.2], yaw_quaternion(0.5), 0.8)])
    return [Episode(str(i), f"gen/val/scene{i % 2}.glb", [0.5, 0.0, 0.25 * i], yaw_quaternion(0.1 * i),
                    "couch", 3.0 + i, 2.5 + i, [goal]) for i in range(4)]


def test_round_trip_is_exact(tmp_path: Path) -> None:
    eps = sample()
    split = write_split(tmp_path, "val_mini", eps, ["chair", "couch"])
    back = sorted(read_episodes(split), key=lambda e: e.episode_id)
    assert back == eps
    assert back[1].start_yaw == pytest.approx(0.1)
    assert read_episodes(tmp_path / "val_mini" / "content" / "scene0.json.gz") == [eps[0], eps[2]]


def test_corrupt_and_truncated_files(tmp_path: Path) -> None:
    split = write_split(tmp_path, "val", sample(), ["couch"])
    content = tmp_path / "val" / "content" / "scene0.json.gz"
    data = content.read_bytes()
    content.write_bytes(data[: len(data) // 2])
    with pytest.raises(UserError, match=r"scene0.json.gz: corrupt or truncated"):
        read_episodes(split)
    content.write_bytes(b"not gzip at all")
    with pytest.raises(UserError, match="corrupt or truncated"):
        read_episodes(split)
    with gzip.open(content, "wt") as f:
        f.write('{"episodes": [{"episode_id": 1}]}')
    with pytest.raises(UserError, match=r"episodes\[0\]: missing or malformed field 'start_position'"):
        read_episodes(split)
    with pytest.raises(UserError, match="no such episode file"):
        read_episodes(tmp_path / "nope.json.gz")
