"""Scene ids and their loading: `rtnav/gen-<seed>` is regenerated from its seed (deterministic)."""

from __future__ import annotations

import functools
import re

from pipeline.errors import UserError
from stages.sim.assets.catalogue import Model, load_catalogue
from stages.sim.navgrid import NavGrid
from stages.sim.navigability import free_space
from stages.sim.scene import Scene
from stages.sim.scenegen import generate_scene

GEN = re.compile(r"^rtnav/gen-(\d+)$")


def scene_id_for(seed: int) -> str:
    return f"rtnav/gen-{seed}"


def load_scene(scene_id: str, catalogue: list[Model] | None = None) -> Scene:
    m = GEN.match(scene_id)
    if m is None:
        raise UserError(f"unknown scene {scene_id!r}: expected a generated scene 'rtnav/gen-<seed>' "
                        "(HM3D .glb scenes are not supported yet)")
    return generate_scene(int(m.group(1)), catalogue if catalogue is not None else load_catalogue())


@functools.lru_cache(maxsize=64)
def cached_scene(scene_id: str) -> Scene:
    return load_scene(scene_id)


def navgrid_of(scene: Scene, robot_radius: float = 0.18) -> NavGrid:
    return free_space(scene.vertices, scene.triangles, scene.floor_y, radius=robot_radius)
