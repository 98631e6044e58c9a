"""Static lighting baked once per scene, so the lit renderer pays nothing for it per frame.

`bake(scene)` returns a `LitMesh`: the scene's triangles with the long ones subdivided (floors,
walls and ceilings are a few big triangles, too coarse to carry a light pool or a contact shadow
per vertex), per-corner smooth normals (angle-weighted vertex normals, kept where they are within
`crease_deg` of the face, else the face's own: cushions round, boxes stay boxes), and per corner
and side of every triangle the linear RGB irradiance of:

- ceiling lights: a grid of small down-facing area lights per room (at most 2x2), Lambertian
  emitters with inverse-square falloff, one jittered shadow ray per vertex and light (soft
  shadows once interpolated);
- a coloured ambient term times ambient occlusion (cosine-weighted rays up to `ao_radius`).

Everything is seeded, so the same scene gives the same bake. Both sides of a triangle are baked
(many models are open sheets or wound inconsistently); the renderer picks the side the ray hits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from stages.sim.assets.models import Material
from stages.sim.patterns import pattern_structure
from stages.sim.scene import Scene


@dataclass(frozen=True)
class LightingConfig:
    max_edge: float = 0.25  # m: triangles with a longer edge are subdivided
    max_split: int = 48  # at most this many segments per edge
    crease_deg: float = 40.0
    light_color: tuple[float, float, float] = (1.0, 0.93, 0.82)  # warm white
    light_power: float = 4.5  # irradiance at 1 m straight under a light, in albedo units (measured: 2.5 -> 4.5 helps)
    light_spacing: float = 3.2  # m between a room's lights (at most 2 x 2 per room)
    light_radius: float = 0.25  # m, the area light's disc
    light_drop: float = 0.25  # m below the ceiling (a pendant lamp)
    light_up: float = 0.3  # share of the lamp's light sent sideways and up (the rest: a downward cosine lobe)
    ambient_color: tuple[float, float, float] = (0.50, 0.48, 0.45)  # the bounce off warm walls and floors
    ao_rays: int = 16  # per side
    ao_radius: float = 0.6  # m
    ao_strength: float = 0.85  # 1: fully occluded ambient is black
    patterns: bool = True  # planks or tiles on floors, skirting and grain on walls (stages.sim.patterns)
    seed: int = 0


@dataclass
class LitMesh:
    """The triangles the lit renderer casts against, with what it needs per hit."""

    vertices: np.ndarray  # (N, 3) float32
    triangles: np.ndarray  # (M, 3) int32
    tri_instance: np.ndarray  # (M,) int32
    tri_material: np.ndarray  # (M,) int32
    tri_uv: np.ndarray  # (M, 3, 2) float32
    corner_normals: np.ndarray  # (M, 3, 3) float32 unit
    irradiance: np.ndarray  # (M, 2, 3, 3) float32: side (front = the winding's normal, back), corner, RGB
    ao: np.ndarray  # (N,) float32 in [0, 1] per unique position's front side (1: open)
    lights: np.ndarray  # (L, 3) float32 light centres
    materials: list[Material]  # the scene's, then the floor and wall patterns (tri_material indexes these)


def subdivide(vertices: np.ndarray, triangles: np.ndarray, max_edge: float, max_split: int = 48
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Triangles with an edge over `max_edge` split uniformly into n^2 (n = ceil(longest / max_edge)).

    Returns vertices, triangles, the parent of each new triangle and its corners' barycentric
    coordinates in the parent (M', 3, 3), so per-corner attributes (UVs) can be carried over.
    Triangles that need no split keep their vertices; the orientation of every piece is its parent's.
    """
    v = np.asarray(vertices, np.float32)
    t = np.asarray(triangles, np.int64)
    p = v[t]  # (M, 3, 3)
    longest = np.max(np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2), axis=1)
    n = np.clip(np.ceil(longest / max_edge), 1, max_split).astype(np.int64)
    keep = np.flatnonzero(n == 1)
    eye = np.broadcast_to(np.eye(3, dtype=np.float32), (len(keep), 3, 3))
    out_v, out_t, out_parent, out_bary = [v], [t[keep]], [keep], [eye]
    offset = len(v)
    for k in np.unique(n[n > 1]):
        idx = np.flatnonzero(n == k)
        ii, jj = np.nonzero(np.add.outer(np.arange(k + 1), np.arange(k + 1)) <= k)
        grid = np.stack([1 - (ii + jj) / k, ii / k, jj / k], axis=1).astype(np.float32)  # (G, 3) barycentric
        at = {(int(a), int(b)): g for g, (a, b) in enumerate(zip(ii, jj, strict=True))}
        sub = []
        for a in range(k):
            for b in range(k - a):
                sub.append((at[a, b], at[a + 1, b], at[a, b + 1]))
                if a + b < k - 1:
                    sub.append((at[a + 1, b], at[a + 1, b + 1], at[a, b + 1]))
        sub_a = np.asarray(sub, np.int64)  # (S, 3) into the grid
        pts = np.einsum("gk,tkd->tgd", grid, p[idx])  # (T, G, 3)
        out_v.append(pts.reshape(-1, 3))
        base = offset + np.arange(len(idx))[:, None, None] * len(grid)
        out_t.append((base + sub_a[None]).reshape(-1, 3))
        out_parent.append(np.repeat(idx, len(sub_a)))
        out_bary.append(np.broadcast_to(grid[sub_a], (len(idx), len(sub_a), 3, 3)).reshape(-1, 3, 3))
        offset += len(idx) * len(grid)
    return (np.concatenate(out_v).astype(np.float32), np.concatenate(out_t).astype(np.int32),
            np.concatenate(out_parent), np.concatenate(out_bary).astype(np.float32))


def weld(vertices: np.ndarray, tol: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """(unique positions, index of each vertex into them): vertices within `tol` (on a grid) are one."""
    q = np.round(np.asarray(vertices, np.float64) / tol).astype(np.int64)
    q -= q.min(axis=0)
    key = (q[:, 0] << 42) | (q[:, 1] << 21) | q[:, 2]
    _, first, inv = np.unique(key, return_index=True, return_inverse=True)
    return np.asarray(vertices, np.float32)[first], inv.reshape(-1)


def corner_normals(vertices: np.ndarray, triangles: np.ndarray, crease_deg: float = 40.0
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-corner unit normals (M, 3, 3), the unit face normals (M, 3), and the welded positions
    (U, 3) with each corner's index into them (M, 3) and their smooth normals (U, 3).

    A corner takes the angle-weighted normal of all faces at its (welded) position when that is
    within `crease_deg` of its own face, else the face normal: sharp edges stay sharp."""
    p = vertices[triangles]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])  # length: twice the area
    face = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), 1e-12)
    pos, inv = weld(vertices)
    corner = inv[triangles]  # (M, 3) into pos
    e1 = np.roll(p, -1, axis=1) - p  # at each corner: to the next corner and to the previous one
    e2 = np.roll(p, 1, axis=1) - p
    cos = np.einsum("mkd,mkd->mk", e1, e2) / np.maximum(np.linalg.norm(e1, axis=2) * np.linalg.norm(e2, axis=2), 1e-12)
    angle = np.arccos(np.clip(cos, -1, 1))  # angle-weighted: a cube's corner gets the diagonal, not a bias
    contrib = face[:, None, :] * angle[..., None]  # (M, 3, 3)
    acc = np.stack([np.bincount(corner.reshape(-1), contrib[..., d].reshape(-1), minlength=len(pos))
                    for d in range(3)], axis=1)
    smooth = acc / np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-12)
    cn = smooth[corner]  # (M, 3, 3)
    ok = np.einsum("mkd,md->mk", cn, face) >= math.cos(math.radians(crease_deg))
    cn = np.where(ok[..., None], cn, face[:, None, :])
    smooth = np.where(np.linalg.norm(acc, axis=1, keepdims=True) > 1e-12, smooth, [0.0, 1.0, 0.0])
    return cn.astype(np.float32), face.astype(np.float32), corner, (pos, smooth.astype(np.float32))


def room_lights(scene: Scene, cfg: LightingConfig) -> tuple[np.ndarray, list[list[int]]]:
    """Light centres (L, 3) and each room's light indices; one grid over the whole scene if it has
    no rooms (HM3D-style)."""
    rects = [r.rect for r in scene.rooms]
    if not rects:
        lo, hi = scene.vertices.min(axis=0), scene.vertices.max(axis=0)
        rects = [(float(lo[0]), float(lo[2]), float(hi[0]), float(hi[2]))]
    y = scene.ceiling_y - cfg.light_drop if scene.rooms else scene.floor_y + 2.3
    lights, per_room = [], []
    for x0, z0, x1, z1 in rects:
        nx = int(min(2 if scene.rooms else 8, max(1, math.ceil((x1 - x0) / cfg.light_spacing))))
        nz = int(min(2 if scene.rooms else 8, max(1, math.ceil((z1 - z0) / cfg.light_spacing))))
        ids = []
        for i in range(nx):
            for j in range(nz):
                ids.append(len(lights))
                lights.append((x0 + (i + 0.5) * (x1 - x0) / nx, y, z0 + (j + 0.5) * (z1 - z0) / nz))
        per_room.append(ids)
    return np.asarray(lights, np.float32), per_room


def _room_of(pos: np.ndarray, scene: Scene) -> np.ndarray:
    """Each position's room (by its x, z; the nearest room's centre where it is in none)."""
    if not scene.rooms:
        return np.zeros(len(pos), np.int64)
    r = np.asarray([room.rect for room in scene.rooms], np.float32)
    x, z = pos[:, 0:1], pos[:, 2:3]
    m = 0.06
    inside = (x >= r[:, 0] - m) & (x <= r[:, 2] + m) & (z >= r[:, 1] - m) & (z <= r[:, 3] + m)
    cx, cz = (r[:, 0] + r[:, 2]) / 2, (r[:, 1] + r[:, 3]) / 2
    dist = np.hypot(x - cx, z - cz) + np.where(inside, 0.0, 1e3)
    return np.argmin(dist, axis=1)


def _cosine_dirs(normals: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """(U, k, 3) float32 cosine-weighted directions about each normal, stratified, randomly rotated
    per point."""
    u1 = ((np.arange(k) + 0.5) / k).astype(np.float32)
    u2 = np.modf(np.arange(k) * 0.618034)[0].astype(np.float32)
    shift = rng.random((len(normals), 2), dtype=np.float32)
    a = np.modf(u1[None] + shift[:, :1])[0]
    b = np.modf(u2[None] + shift[:, 1:])[0]
    r, phi = np.sqrt(a), np.float32(2 * np.pi) * b
    local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(0, 1 - a))], axis=-1)  # (U, k, 3)
    n = normals.astype(np.float32)
    helper = np.where(np.abs(n[:, 1:2]) < 0.9, np.float32([[0, 1, 0]]), np.float32([[1, 0, 0]]))
    t1 = np.cross(helper, n)
    t1 /= np.maximum(np.linalg.norm(t1, axis=1, keepdims=True), 1e-12)
    basis = np.stack([t1, np.cross(n, t1), n], axis=1)  # (U, 3, 3): rows t1, t2, n
    return np.matmul(local, basis)


def _occluded(rc: o3d.t.geometry.RaycastingScene, origins: np.ndarray, dirs: np.ndarray, tfar: float | np.ndarray,
              threads: int) -> np.ndarray:
    """Any hit within `tfar` (a scalar, or one per ray: the direction is then scaled so 1 is its end)."""
    if not np.isscalar(tfar):
        dirs = dirs * np.asarray(tfar, np.float32).reshape(-1, 1)
        tfar = 1.0
    rays = np.concatenate([origins, dirs], axis=-1, dtype=np.float32).reshape(-1, 6)
    return rc.test_occlusions(o3d.core.Tensor(rays), tfar=float(tfar), nthreads=threads).numpy()


def bake(scene: Scene, cfg: LightingConfig = LightingConfig(), threads: int = 0) -> LitMesh:
    """Subdivide, smooth the normals and bake direct light (with shadows) and ambient occlusion."""
    rng = np.random.default_rng(cfg.seed)
    v, t, parent, bary = subdivide(scene.vertices, scene.triangles, cfg.max_edge, cfg.max_split)
    uv = np.einsum("mkj,mjd->mkd", bary, scene.tri_uv[parent]).astype(np.float32)
    cn, _face, corner, (pos, smooth) = corner_normals(v, t, cfg.crease_deg)
    rc = o3d.t.geometry.RaycastingScene(nthreads=threads) if threads else o3d.t.geometry.RaycastingScene()
    mesh = o3d.t.geometry.TriangleMesh()
    mesh.vertex.positions = o3d.core.Tensor(v, o3d.core.float32)
    mesh.triangle.indices = o3d.core.Tensor(t, o3d.core.int32)
    rc.add_triangles(mesh)
    eps = 2e-3
    # ambient occlusion per welded position and side: cosine-weighted rays up to ao_radius
    ao = np.empty((2, len(pos)), np.float32)
    for s, sign in enumerate((1.0, -1.0)):
        n = smooth * sign
        dirs = _cosine_dirs(n, cfg.ao_rays, rng)
        hit = _occluded(rc, (pos + eps * n)[:, None, :].repeat(cfg.ao_rays, 1), dirs, cfg.ao_radius, threads)
        ao[s] = 1.0 - hit.reshape(len(pos), cfg.ao_rays).mean(axis=1)
    ambient = 1.0 - cfg.ao_strength * (1.0 - ao)  # (2, U)
    # direct light: each position sees the lights of its room, one jittered shadow ray per light
    lights, per_room = room_lights(scene, cfg)
    room = _room_of(pos, scene)
    slots = max(len(ids) for ids in per_room)
    table = np.full((len(per_room), slots), -1, np.int64)
    for i, ids in enumerate(per_room):
        table[i, : len(ids)] = ids
    lid = table[room]  # (U, slots)
    irr = np.zeros((len(t), 2, 3), np.float32)  # per corner and side: scalar direct irradiance, later RGB
    for k in range(slots):
        has = lid[:, k] >= 0
        idx = np.flatnonzero(has)
        if not len(idx):
            continue
        ang = rng.random(len(idx)) * 2 * np.pi
        rad = cfg.light_radius * np.sqrt(rng.random(len(idx)))
        target = lights[lid[idx, k]] + np.stack([rad * np.cos(ang), np.zeros_like(rad), rad * np.sin(ang)], 1)
        to = lights[lid[idx, k]] - pos[idx]  # shading from the lamp's centre (no jitter noise) ...
        dist = np.linalg.norm(to, axis=1)
        ldir = to / np.maximum(dist, 1e-6)[:, None]
        side = np.where(np.einsum("ud,ud->u", smooth[idx], ldir) >= 0, 1.0, -1.0)[:, None]
        origin = pos[idx] + eps * side * smooth[idx]
        sray = target - origin  # ... visibility towards a jittered point of its disc: soft shadows
        slen = np.linalg.norm(sray, axis=1)
        vis = ~_occluded(rc, origin, sray / np.maximum(slen, 1e-6)[:, None], slen - 0.02, threads)
        emit = cfg.light_up + (1 - cfg.light_up) * np.maximum(0.0, -ldir[:, 1])
        e_pos = np.zeros(len(pos), np.float32)
        e_pos[idx] = vis * emit * cfg.light_power / np.maximum(dist, 0.5) ** 2
        ld = np.zeros((len(pos), 3), np.float32)
        ld[idx] = ldir
        cos = np.einsum("mkd,mkd->mk", cn, ld[corner])  # per corner, to this position's light sample
        e = e_pos[corner]
        irr[:, 0] += np.maximum(cos, 0) * e
        irr[:, 1] += np.maximum(-cos, 0) * e
    light_rgb = np.asarray(cfg.light_color, np.float32)
    amb_rgb = np.asarray(cfg.ambient_color, np.float32)
    out = np.empty((len(t), 2, 3, 3), np.float32)
    for s in range(2):
        out[:, s] = irr[:, s, :, None] * light_rgb + ambient[s][corner][..., None] * amb_rgb
    inst = scene.tri_instance[parent]
    if cfg.patterns:
        mat, uv, materials = pattern_structure(v, t, inst, scene.tri_material[parent], uv, scene.materials,
                                               scene.floor_y, cfg.seed)
    else:
        mat, materials = scene.tri_material[parent], list(scene.materials)
    return LitMesh(v, t, inst, mat, uv, cn, out, ao[0], lights, materials)


DEFAULT_CONFIG = LightingConfig()
_BAKED: dict[tuple[str, int], LitMesh] = {}


def baked(scene: Scene, threads: int = 0) -> LitMesh:
    """The scene's bake, done once: kept on the scene, and shared by copies that share its vertices
    (the sim stage makes one copy per floor height)."""
    if isinstance(scene.lit, LitMesh):
        return scene.lit
    key = (scene.scene_id, id(scene.vertices))
    if key not in _BAKED:
        if len(_BAKED) >= 8:
            _BAKED.pop(next(iter(_BAKED)))
        _BAKED[key] = bake(scene, DEFAULT_CONFIG, threads=threads)
    scene.lit = _BAKED[key]
    return scene.lit
