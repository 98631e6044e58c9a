"""ObjectNav episodes in habitat-lab's format (ObjectNav-v1), written and read by the same code.

Layout: `<dir>/<split>/<split>.json.gz` (category maps; episodes may be empty) and, per scene,
`<dir>/<split>/content/<scene>.json.gz` with `episodes` and `goals_by_category`, keyed
`<scene file>_<category>`. Positions are [x, y, z] with y up; rotations are quaternions [x, y, z, w].
The loader reads real HM3D episode files as they are; a corrupt or truncated file is a one-line
error naming it.
"""

from __future__ import annotations

import gzip
import json
import math
import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.errors import UserError


@dataclass
class ViewPoint:
    position: list[float]
    rotation: list[float]
    iou: float = 1.0


@dataclass
class Goal:
    position: list[float]
    object_id: int
    object_name: str
    object_category: str
    room_id: str | None = None
    room_name: str | None = None
    view_points: list[ViewPoint] = field(default_factory=list)


@dataclass
class Episode:
    episode_id: str
    scene_id: str
    start_position: list[float]
    start_rotation: list[float]
    object_category: str
    geodesic_distance: float
    euclidean_distance: float = 0.0
    goals: list[Goal] = field(default_factory=list)  # resolved from goals_by_category on load

    @property
    def start_yaw(self) -> float:
        """Yaw about +y of the start rotation (0 faces -z)."""
        _x, y, _z, w = self.start_rotation
        return 2.0 * math.atan2(y, w)


def yaw_quaternion(yaw: float) -> list[float]:
    """[x, y, z, w] of a rotation by `yaw` about +y."""
    return [0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2)]


def goals_key(scene_id: str, category: str) -> str:
    return f"{os.path.basename(scene_id)}_{category}"


def _goal_json(g: Goal) -> dict[str, Any]:
    return {"position": g.position, "radius": None, "object_id": g.object_id, "object_name": g.object_name,
            "object_name_id": None, "object_category": g.object_category, "room_id": g.room_id,
            "room_name": g.room_name,
            "view_points": [{"agent_state": {"position": v.position, "rotation": v.rotation}, "iou": v.iou}
                            for v in g.view_points]}


def _episode_json(e: Episode) -> dict[str, Any]:
    return {"episode_id": e.episode_id, "scene_id": e.scene_id, "scene_dataset_config": "default",
            "additional_obj_config_paths": [], "start_position": e.start_position,
            "start_rotation": e.start_rotation, "info": {"geodesic_distance": e.geodesic_distance,
                                                         "euclidean_distance": e.euclidean_distance},
            "goals": [], "start_room": None, "shortest_paths": None, "object_category": e.object_category}


def write_split(out_dir: Path, split: str, episodes: list[Episode], categories: list[str]) -> Path:
    """Write the split file and one content file per scene; returns the split file's path."""
    root = Path(out_dir) / split
    (root / "content").mkdir(parents=True, exist_ok=True)
    cat_ids = {c: i for i, c in enumerate(categories)}
    by_scene: dict[str, list[Episode]] = {}
    for e in episodes:
        by_scene.setdefault(e.scene_id, []).append(e)
    for scene_id, eps in by_scene.items():
        goals: dict[str, list[dict[str, Any]]] = {}
        for e in eps:
            key = goals_key(scene_id, e.object_category)
            if key not in goals:
                goals[key] = [_goal_json(g) for g in e.goals]
        doc = {"episodes": [_episode_json(e) for e in eps], "goals_by_category": goals,
               "category_to_task_category_id": cat_ids, "category_to_scene_annotation_category_id": cat_ids}
        _write_gz(root / "content" / f"{scene_name(scene_id)}.json.gz", doc)
    split_path = root / f"{split}.json.gz"
    _write_gz(split_path, {"episodes": [], "category_to_task_category_id": cat_ids,
                           "category_to_scene_annotation_category_id": cat_ids})
    return split_path


def scene_name(scene_id: str) -> str:
    """`.../TEEsavR23oF.basis.glb` -> `TEEsavR23oF` (the content file's name in HM3D's layout)."""
    return os.path.basename(scene_id).split(".")[0]


def _write_gz(path: Path, doc: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with gzip.open(tmp, "wt", encoding="utf-8") as f:
        json.dump(doc, f)
    tmp.replace(path)


def _read_gz(path: Path) -> Any:
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        raise UserError(f"{path}: no such episode file") from None
    except (OSError, EOFError, zlib.error) as exc:
        raise UserError(f"{path}: corrupt or truncated gzip ({exc})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: not valid JSON ({exc})") from None


def _parse(path: Path, doc: Any) -> list[Episode]:
    if not isinstance(doc, dict) or not isinstance(doc.get("episodes"), list):
        raise UserError(f"{path}: not an ObjectNav episode file (no 'episodes' list)")
    goals_by_cat = doc.get("goals_by_category", {})
    if not isinstance(goals_by_cat, dict):
        raise UserError(f"{path}: goals_by_category must be a mapping")
    out = []
    for i, e in enumerate(doc["episodes"]):
        try:
            if len(e["start_position"]) != 3 or len(e["start_rotation"]) != 4:
                raise ValueError("'start_position' needs 3 numbers and 'start_rotation' 4")
            key = goals_key(e["scene_id"], e["object_category"])
            goals = [Goal(g["position"], int(g["object_id"]), str(g.get("object_name", "")),
                          g.get("object_category", e["object_category"]), g.get("room_id"), g.get("room_name"),
                          [ViewPoint(v["agent_state"]["position"], v["agent_state"]["rotation"], v.get("iou", 1.0))
                           for v in g.get("view_points", [])])
                     for g in goals_by_cat.get(key, [])]
            out.append(Episode(str(e["episode_id"]), e["scene_id"], [float(v) for v in e["start_position"]],
                               [float(v) for v in e["start_rotation"]], e["object_category"],
                               float(e["info"]["geodesic_distance"]),
                               float(e["info"].get("euclidean_distance", 0.0)), goals))
        except (KeyError, TypeError, ValueError) as exc:
            raise UserError(f"{path}: episodes[{i}]: missing or malformed field {exc}") from None
    return out


def read_episodes(path: str | Path) -> list[Episode]:
    """All episodes of a split file (following its content/ folder) or of one content file."""
    path = Path(path)
    doc = _read_gz(path)
    episodes = _parse(path, doc)
    content = path.parent / "content"
    if not episodes and content.is_dir():
        for f in sorted(content.glob("*.json.gz")):
            episodes += _parse(f, _read_gz(f))
    return episodes
