"""HM3D-style scenes: a `.glb` mesh plus `.semantic.glb` and `.semantic.txt`, into the same Scene.

`.semantic.txt` starts with `HM3D Semantic Annotations`, then one object per line:
`id,RRGGBB,"category",room_id`; the semantic mesh carries those colours per vertex (the HM3D-Semantics format).
Each triangle of the render mesh takes the instance of the nearest semantic triangle, so the two
meshes need not share a triangulation. Categories map to ours by the same head-noun rule as the
furniture catalogue (HM3D's "sofa" is a couch); unmapped ones (walls, floors, ...) are structure.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import open3d as o3d
import trimesh

from pipeline.errors import UserError
from stages.common.categories import CATEGORY_ID
from stages.sim.assets.catalogue import categorise
from stages.sim.assets.models import from_trimesh
from stages.sim.scene import Room, Scene, SceneObject

HEADER = "HM3D Semantic Annotations"


def read_semantic_txt(path: Path) -> dict[int, tuple[int, str, str]]:
    """colour (0xRRGGBB) -> (object id, category name, room id)."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise UserError(f"{path}: no such semantic file") from None
    if not lines or lines[0].strip() != HEADER:
        raise UserError(f"{path}: not an HM3D semantic file (first line must be {HEADER!r})")
    out = {}
    for n, row in enumerate(csv.reader(lines[1:]), start=2):
        if not row:
            continue
        try:
            oid, color, name, room = int(row[0]), int(row[1], 16), row[2], row[3].strip()
        except (IndexError, ValueError):
            raise UserError(f"{path}: line {n}: expected id,RRGGBB,\"category\",room_id") from None
        out[color] = (oid, name, room)
    return out


def _load(path: Path) -> trimesh.Scene:
    if not path.exists():
        raise UserError(f"{path}: no such scene mesh")
    try:
        return trimesh.load(str(path), force="scene", process=False)
    except Exception as exc:
        raise UserError(f"{path}: cannot load the mesh ({exc})") from None


def load_hm3d(glb: Path, semantic_glb: Path, semantic_txt: Path, scene_id: str,
              floor_y: float | None = None) -> Scene:
    """The scene; its floor is `floor_y`, else the mesh's lowest point (one storey)."""
    render = from_trimesh(_load(glb))
    if floor_y is None:
        floor_y = float(render.vertices[:, 1].min())
    semantic = from_trimesh(_load(semantic_glb))
    table = read_semantic_txt(semantic_txt)
    sem_rgb = np.stack([m.color for m in semantic.materials]).astype(np.int64)[semantic.tri_material]
    sem_color = (sem_rgb[:, 0] << 16) | (sem_rgb[:, 1] << 8) | sem_rgb[:, 2]
    # Nearest semantic triangle of each render triangle's centroid.
    rc = o3d.t.geometry.RaycastingScene()
    mesh = o3d.t.geometry.TriangleMesh()
    mesh.vertex.positions = o3d.core.Tensor(semantic.vertices.astype(np.float32))
    mesh.triangle.indices = o3d.core.Tensor(semantic.triangles.astype(np.int32))
    rc.add_triangles(mesh)
    centroids = render.vertices[render.triangles].mean(axis=1).astype(np.float32)
    nearest = rc.compute_closest_points(o3d.core.Tensor(centroids))["primitive_ids"].numpy().astype(np.int64)
    tri_hm3d_id = np.array([table.get(int(c), (0, "", ""))[0] for c in sem_color], np.int64)[nearest]
    objects, instance_of, rooms = [], {0: 0}, {}
    for oid, name, room in sorted(table.values()):
        cat = name if name in CATEGORY_ID else categorise(name)
        rooms.setdefault(room, Room(len(rooms), f"room {room}", (0.0, 0.0, 0.0, 0.0)))
        if cat is None:
            continue
        sel = tri_hm3d_id == oid
        if not sel.any():
            continue
        pts = render.vertices[render.triangles[sel].ravel()]
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        instance_of[oid] = len(objects) + 1
        objects.append(SceneObject(len(objects) + 1, cat, name, f"hm3d:{oid}", rooms[room].room_id,
                                   (float((lo[0] + hi[0]) / 2), float(lo[1]), float((lo[2] + hi[2]) / 2)), 0.0,
                                   (float(hi[0] - lo[0]), float(hi[1] - lo[1]), float(hi[2] - lo[2]))))
    tri_instance = np.array([instance_of.get(int(i), 0) for i in tri_hm3d_id], np.int32)
    cat_of = np.zeros(len(objects) + 1, np.int32)
    for o in objects:
        cat_of[o.object_id] = CATEGORY_ID[o.category]
    top = float(render.vertices[:, 1].max())
    return Scene(scene_id, list(rooms.values()), objects, render.vertices.astype(np.float32),
                 render.triangles.astype(np.int32), tri_instance, render.tri_material, render.tri_uv,
                 render.materials, floor_y, top, cat_of)
