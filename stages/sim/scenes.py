"""Scene ids and their loading: `rtnav/gen-<seed>` is regenerated from its seed (deterministic)."""

from __future__ import annotations

import functools
import os
import re
from pathlib import Path

from pipeline.errors import UserError
from stages.common.navgrid import NavGrid
from stages.sim.assets.catalogue import Model, load_catalogue
from stages.sim.navigability import free_space
from stages.sim.scene import Scene
from stages.sim.scenegen import generate_scene

GEN = re.compile(r"^rtnav/gen-(\d+)$")


def scene_id_for(seed: int) -> str:
    return f"rtnav/gen-{seed}"


def scenes_root() -> Path:
    """Where HM3D-style scene ids are resolved: $RTNAV_SCENES, else data/scene_datasets."""
    return Path(os.environ.get("RTNAV_SCENES", "data/scene_datasets"))


def load_scene(scene_id: str, catalogue: list[Model] | None = None) -> Scene:
    """A generated scene (`rtnav/gen-<seed>`) or an HM3D-style one (`<path>.glb` under scenes_root(),
    with `.semantic.glb` and `.semantic.txt` beside it; its floor is the mesh's lowest point)."""
    m = GEN.match(scene_id)
    if m is not None:
        return generate_scene(int(m.group(1)), catalogue if catalogue is not None else load_catalogue())
    if scene_id.endswith(".glb"):
        glb = scenes_root() / scene_id
        stem = str(glb)[: -len(".basis.glb")] if str(glb).endswith(".basis.glb") else str(glb)[: -len(".glb")]
        if not glb.exists():
            raise UserError(f"unknown scene {scene_id!r}: no such file {glb}")
        import trimesh

        from stages.sim.hm3d import load_hm3d

        floor_y = float(trimesh.load(str(glb), force="scene", process=False).bounds[0][1])
        return load_hm3d(glb, Path(stem + ".semantic.glb"), Path(stem + ".semantic.txt"), scene_id, floor_y)
    raise UserError(f"unknown scene {scene_id!r}: expected 'rtnav/gen-<seed>' or an HM3D '.glb' path")


@functools.lru_cache(maxsize=64)
def cached_scene(scene_id: str) -> Scene:
    return load_scene(scene_id)


def navgrid_of(scene: Scene, robot_radius: float = 0.18) -> NavGrid:
    return free_space(scene.vertices, scene.triangles, scene.floor_y, radius=robot_radius)
