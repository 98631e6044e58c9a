"""Loading a catalogue model (OBJ + MTL + textures, through trimesh) as plain triangle arrays.

Models are extracted from their library into the cache on first use (a local zip, never a
download), turned by the catalogue's model rotation, scaled to its size (cm in the catalogue,
metres here), stood on y = 0 and centred on x = z = 0: the front faces +z. Each triangle keeps its
material (a colour, or a texture with UVs) so the renderer can sample textures.
"""

from __future__ import annotations

import functools
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from pipeline.errors import UserError
from stages.sim.assets.catalogue import FURNITURE_DIR, Model, cache_dir


@dataclass
class Material:
    color: np.ndarray  # (3,) uint8, the diffuse colour (a texture's mean colour if textured)
    texture: np.ndarray | None = None  # (H, W, 3) uint8


@dataclass
class TriMesh:
    vertices: np.ndarray  # (N, 3) float32
    triangles: np.ndarray  # (M, 3) int32
    tri_material: np.ndarray  # (M,) int32 into materials
    tri_uv: np.ndarray  # (M, 3, 2) float32 (zeros where untextured)
    materials: list[Material]

    @property
    def bounds(self) -> np.ndarray:
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])


def _extract(model: Model, root: Path) -> Path:
    folder = model.obj.rsplit("/", 1)[0] + "/"
    target = root / "models" / re.sub(r"[^A-Za-z0-9_.-]", "_", model.id)
    obj = target / model.obj
    if obj.exists():
        return obj
    lib = root / "pkg" / FURNITURE_DIR / model.library
    if not lib.exists():
        raise UserError(f"{lib}: furniture library missing; run `make assets`")
    with zipfile.ZipFile(lib) as z:
        for name in z.namelist():
            if name.startswith(folder) and not name.endswith("/"):
                z.extract(name, target)
    return obj


def _material_of(visual: object) -> tuple[Material, np.ndarray | None]:
    mat = getattr(visual, "material", None)
    uv = getattr(visual, "uv", None)
    image = getattr(mat, "image", None)
    if image is not None and uv is not None:
        tex = np.asarray(image.convert("RGB"), dtype=np.uint8)
        return Material(tex.reshape(-1, 3).mean(axis=0).astype(np.uint8), tex), np.asarray(uv, np.float32)
    color = getattr(mat, "main_color", None)
    if color is None:
        color = getattr(mat, "diffuse", None)
    if color is None:
        color = np.array([180, 180, 180, 255])
    return Material(np.asarray(color[:3], dtype=np.uint8)), None


def from_trimesh(loaded: object) -> TriMesh:
    """A trimesh Scene or Trimesh as our triangle arrays, one material per sub-mesh (unscaled)."""
    verts, tris, tri_mat, tri_uv, materials = [], [], [], [], []
    offset = 0
    geoms = loaded.dump() if isinstance(loaded, trimesh.Scene) else [loaded]
    for geom in geoms:
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue
        f = np.asarray(geom.faces, np.int32)
        v = np.asarray(geom.vertices, np.float32)
        colors = getattr(geom.visual, "vertex_colors", None) if geom.visual.kind == "vertex" else None
        if colors is not None:  # per-vertex colours (HM3D's semantic meshes): one material per face colour
            face_rgb = np.asarray(colors)[f[:, 0], :3].astype(np.uint8)
            uniq, inv = np.unique(face_rgb, axis=0, return_inverse=True)
            materials += [Material(c) for c in uniq]
            tri_mat.append((inv.reshape(-1) + len(materials) - len(uniq)).astype(np.int32))
            tri_uv.append(np.zeros((len(f), 3, 2), np.float32))
        else:
            mat, uv = _material_of(geom.visual)
            materials.append(mat)
            tri_mat.append(np.full(len(f), len(materials) - 1, np.int32))
            tri_uv.append(uv[f] if uv is not None and len(uv) == len(v) else np.zeros((len(f), 3, 2), np.float32))
        verts.append(v)
        tris.append(f + offset)
        offset += len(v)
    if not verts:
        raise ValueError("no triangles")
    return TriMesh(np.concatenate(verts), np.concatenate(tris), np.concatenate(tri_mat), np.concatenate(tri_uv),
                   materials)


def _rotated(v: np.ndarray, rotation: np.ndarray, size: tuple[float, float, float]) -> np.ndarray:
    """The OBJ's vertices in Sweet Home 3D's axes (y up, front +z). A few entries give their size
    before the rotation (a 1.7 x 0.9 m table whose rotated OBJ is 0.9 x 1.7): where the turned
    proportions fit the size worse than the raw ones, the rotation is left out rather than the
    model stretched."""
    turned = v @ rotation.T

    def misfit(p: np.ndarray) -> float:
        ext = np.maximum(p.max(axis=0) - p.min(axis=0), 1e-6)
        return float(np.abs(np.log(ext / ext[1]) - np.log(np.maximum(size, 1e-6) / size[1])).sum())

    return turned if misfit(turned) <= misfit(v) else v


@functools.lru_cache(maxsize=256)
def load_model(model: Model, root: Path | None = None) -> TriMesh:
    path = _extract(model, root or cache_dir())
    try:
        mesh = from_trimesh(trimesh.load(str(path), force="scene", process=False))
    except Exception as exc:  # a broken model file: say which
        raise UserError(f"{path}: cannot load model {model.id!r} ({exc})") from None
    v = mesh.vertices
    if model.rotation is not None:
        v = _rotated(v, np.asarray(model.rotation, np.float32).reshape(3, 3), model.size_m)
    lo, hi = v.min(axis=0), v.max(axis=0)
    ext = np.maximum(hi - lo, 1e-6)
    v = (v - (lo + hi) / 2) / ext * np.asarray(model.size_m, np.float32)
    v[:, 1] += model.size_m[1] / 2
    return TriMesh(v.astype(np.float32), mesh.triangles, mesh.tri_material, mesh.tri_uv, mesh.materials)


def box(size: tuple[float, float, float], color: tuple[int, int, int], bottom: bool = True) -> TriMesh:
    """An axis-aligned box on y = 0, centred on x = z = 0 (walls leave out the bottom face, so a
    downward ray that starts inside a wall meets nothing)."""
    w, h, d = size
    x, z = w / 2, d / 2
    v = np.array([[-x, 0, -z], [x, 0, -z], [x, 0, z], [-x, 0, z],
                  [-x, h, -z], [x, h, -z], [x, h, z], [-x, h, z]], np.float32)
    faces = [[4, 6, 5], [4, 7, 6],  # top
             [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]]
    if bottom:
        faces += [[0, 2, 1], [0, 3, 2]]
    f = np.array(faces, np.int32)
    return TriMesh(v, f, np.zeros(len(f), np.int32), np.zeros((len(f), 3, 2), np.float32),
                   [Material(np.array(color, np.uint8))])


def quad(x0: float, z0: float, x1: float, z1: float, y: float, color: tuple[int, int, int]) -> TriMesh:
    """A horizontal rectangle at height y."""
    v = np.array([[x0, y, z0], [x1, y, z0], [x1, y, z1], [x0, y, z1]], np.float32)
    f = np.array([[0, 2, 1], [0, 3, 2]], np.int32)
    return TriMesh(v, f, np.zeros(2, np.int32), np.zeros((2, 3, 2), np.float32), [Material(np.array(color, np.uint8))])


def transformed(mesh: TriMesh, x: float, z: float, yaw: float, y: float = 0.0) -> TriMesh:
    """The mesh rotated by `yaw` about +y and moved to (x, y, z)."""
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], np.float32)
    v = mesh.vertices @ rot.T + np.array([x, y, z], np.float32)
    return TriMesh(v, mesh.triangles, mesh.tri_material, mesh.tri_uv, mesh.materials)
