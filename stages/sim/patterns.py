"""Procedural floor and wall patterns for the lit renderer, seeded (the same image every time).

Structure triangles (instance 0) with a plain colour get a texture of that colour and planar UVs
in metres: wooden planks (the default floor), tiles (light floors: bathrooms, kitchens), and walls
with a skirting board and a faint plaster grain. Ceilings stay plain.
"""

from __future__ import annotations

import numpy as np

from stages.sim.assets.models import Material

PLANK_TILE = 1.2  # m covered by one floor texture (8 planks across, one plank length)
TILE_TILE = 0.6  # m covered by one tile texture (2 x 2 tiles)
WALL_TILE = 2.5  # m: a wall texture spans the wall's height (and as much along it)


def _noise(rng: np.random.Generator, shape: tuple[int, int], blur: tuple[int, int]) -> np.ndarray:
    import cv2

    n = rng.normal(0, 1, shape).astype(np.float32)
    n = cv2.blur(n, blur)
    return n / max(float(n.std()), 1e-6)


def planks(color: np.ndarray, rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Wooden planks running along v: per-plank tone, grain along the plank, dark joints."""
    rows = 8
    c = color.astype(np.float32)
    tex = np.empty((size, size, 3), np.float32)
    grain = _noise(rng, (size, size), (1, 25))  # streaks along v (rows of the image)
    w = size // rows
    for i in range(rows):
        tone = 1.0 + 0.12 * rng.standard_normal()
        tex[:, i * w:(i + 1) * w] = c * tone
    tex *= (1.0 + 0.06 * grain)[..., None]
    tex[:, ::w] *= 0.55  # joints between planks
    offsets = rng.integers(0, size, rows)
    for i in range(rows):  # the plank ends, staggered
        tex[offsets[i], i * w:(i + 1) * w] *= 0.6
    return np.clip(tex, 0, 255).astype(np.uint8)


def tiles(color: np.ndarray, rng: np.random.Generator, size: int = 128) -> np.ndarray:
    """2 x 2 square tiles with grout lines and a slight per-tile tone."""
    c = color.astype(np.float32)
    tex = np.empty((size, size, 3), np.float32)
    h = size // 2
    for i in range(2):
        for j in range(2):
            tex[i * h:(i + 1) * h, j * h:(j + 1) * h] = c * (1.0 + 0.04 * rng.standard_normal())
    tex *= (1.0 + 0.02 * _noise(rng, (size, size), (3, 3)))[..., None]
    g = max(1, size // 64)
    for k in (0, h):
        tex[k:k + g] = c * 0.72
        tex[:, k:k + g] = c * 0.72
    return np.clip(tex, 0, 255).astype(np.uint8)


def wall(color: np.ndarray, rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Rows run top (v = 1) to bottom (v = 0): plaster grain, a white skirting board at the bottom."""
    c = color.astype(np.float32)
    tex = c * (1.0 + 0.015 * _noise(rng, (size, size), (5, 5)))[..., None]
    skirt = max(2, int(size * 0.08 / WALL_TILE))  # 8 cm
    tex[size - skirt:] = np.array([245, 245, 240], np.float32)
    tex[size - skirt] *= 0.8  # its top edge
    return np.clip(tex, 0, 255).astype(np.uint8)


def pattern_structure(vertices: np.ndarray, triangles: np.ndarray, tri_instance: np.ndarray,
                      tri_material: np.ndarray, tri_uv: np.ndarray, materials: list[Material], floor_y: float,
                      seed: int = 0) -> tuple[np.ndarray, np.ndarray, list[Material]]:
    """New (tri_material, tri_uv, materials): patterned floors and walls, everything else as it was."""
    rng = np.random.default_rng(seed)
    p = vertices[triangles]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    plain = np.array([m.texture is None for m in materials])[tri_material] & (tri_instance == 0)
    floor = plain & (np.abs(n[:, 1]) > 0.99) & (np.abs(p[:, :, 1] - floor_y).max(axis=1) < 0.02)
    walls = plain & (np.abs(n[:, 1]) < 0.01)
    mats = list(materials)
    new_mat, new_uv = tri_material.copy(), tri_uv.copy()
    made: dict[tuple[str, int], int] = {}
    for kind, sel in (("floor", floor), ("wall", walls)):
        for m in np.unique(tri_material[sel]):
            color = materials[m].color
            if kind == "floor":
                tex = tiles(color, rng) if float(color.mean()) > 160 else planks(color, rng)
            else:
                tex = wall(color, rng)
            made[kind, int(m)] = len(mats)
            mats.append(Material(color, tex))
        idx = np.flatnonzero(sel)
        if not len(idx):
            continue
        new_mat[idx] = [made[kind, int(m)] for m in tri_material[idx]]
        q = p[idx]
        if kind == "floor":
            scale = np.where(np.array([materials[m].color.mean() > 160 for m in tri_material[idx]]), TILE_TILE,
                             PLANK_TILE)[:, None]
            new_uv[idx] = np.stack([q[..., 0] / scale, q[..., 2] / scale], axis=-1)
        else:
            along = np.where((np.abs(n[idx, 0]) > 0.5)[:, None], q[..., 2], q[..., 0])
            v = np.clip((q[..., 1] - floor_y) / WALL_TILE, 0, 0.999)
            new_uv[idx] = np.stack([along / WALL_TILE, v], axis=-1)
    return new_mat, new_uv.astype(np.float32), mats
