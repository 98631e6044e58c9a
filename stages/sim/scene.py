"""A scene: rooms, objects with instance ids and categories, and one merged triangle soup.

Every triangle knows its instance (0 for structure: floors, walls, ceilings) and its material, so
one ray cast gives RGB, depth and instance and category masks together.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stages.common.categories import CATEGORY_ID
from stages.sim.assets.models import Material, TriMesh


@dataclass
class Room:
    room_id: int
    kind: str
    rect: tuple[float, float, float, float]  # x0, z0, x1, z1 (interior)


@dataclass
class SceneObject:
    object_id: int  # the instance id in masks (>= 1)
    category: str
    name: str
    model_id: str
    room_id: int
    position: tuple[float, float, float]  # x, y (bottom), z
    yaw: float
    size: tuple[float, float, float]  # width, height, depth (m)


@dataclass
class Scene:
    scene_id: str
    rooms: list[Room]
    objects: list[SceneObject]
    vertices: np.ndarray  # (N, 3) float32
    triangles: np.ndarray  # (M, 3) int32
    tri_instance: np.ndarray  # (M,) int32
    tri_material: np.ndarray  # (M,) int32
    tri_uv: np.ndarray  # (M, 3, 2) float32
    materials: list[Material]
    floor_y: float = 0.0
    ceiling_y: float = 2.5
    instance_category: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int32))  # id -> category id
    lit: object | None = field(default=None, repr=False, compare=False)  # stages.sim.lighting.LitMesh, once baked

    def objects_of(self, category: str) -> list[SceneObject]:
        return [o for o in self.objects if o.category == category]


class SceneBuilder:
    """Collects meshes (each tagged with an instance id) and merges them into a Scene."""

    def __init__(self) -> None:
        self.parts: list[tuple[TriMesh, int]] = []
        self.objects: list[SceneObject] = []
        self.rooms: list[Room] = []

    def add(self, mesh: TriMesh, instance: int = 0) -> None:
        self.parts.append((mesh, instance))

    def build(self, scene_id: str, ceiling_y: float) -> Scene:
        verts, tris, inst, mats, uvs, materials = [], [], [], [], [], []
        offset = 0
        for mesh, instance in self.parts:
            verts.append(mesh.vertices)
            tris.append(mesh.triangles + offset)
            inst.append(np.full(len(mesh.triangles), instance, np.int32))
            mats.append(mesh.tri_material + len(materials))
            uvs.append(mesh.tri_uv)
            materials += mesh.materials
            offset += len(mesh.vertices)
        cat = np.zeros(max([o.object_id for o in self.objects], default=0) + 1, np.int32)
        for o in self.objects:
            cat[o.object_id] = CATEGORY_ID[o.category]
        return Scene(scene_id, self.rooms, self.objects, np.concatenate(verts).astype(np.float32),
                     np.concatenate(tris).astype(np.int32), np.concatenate(inst), np.concatenate(mats),
                     np.concatenate(uvs).astype(np.float32), materials, 0.0, ceiling_y, cat)
