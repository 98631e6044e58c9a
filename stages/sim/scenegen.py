"""Seeded multi-room apartments furnished by room priors. The same seed gives the same scene anywhere.

The footprint is split recursively (a binary space partition) into 3 to 8 rooms; every split wall
gets one doorway, so all rooms connect, and no later wall ends in an earlier one's doorway. Rooms
are typed by size (the largest is the living room, the smallest the bathroom), then furnished from
the catalogue: beds in bedrooms, toilets in bathrooms, couches and TVs in living rooms, chairs at
tables, plants anywhere, plus distractors. Pieces against a wall face the room; TVs stand on a
cabinet (or hang, if the model is a wall TV), and wall-mounted models hang at the catalogue's
elevation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stages.sim.assets.catalogue import Model
from stages.sim.assets.models import box, load_model, quad, transformed
from stages.sim.scene import Room, Scene, SceneBuilder, SceneObject

WALL_T = 0.1
WALL_H = 2.5
DOOR_W = 0.9
DOOR_CLEAR = 0.05  # m between a doorway and a wall ending in its wall: the half thickness, the opening stays whole
MIN_ROOM = 2.4

ROOM_PRIORS: dict[str, list[tuple[str, int, int]]] = {
    "living room": [("couch", 1, 1), ("tv", 1, 1), ("table", 0, 1), ("plant", 1, 2), ("chair", 0, 1), ("lamp", 0, 1)],
    "bathroom": [("toilet", 1, 1), ("sink", 1, 1), ("bathtub", 0, 1)],
    "kitchen": [("refrigerator", 1, 1), ("sink", 0, 1), ("table", 0, 1), ("chair", 0, 2)],
    "bedroom": [("bed", 1, 1), ("cabinet", 0, 1), ("plant", 0, 1), ("chair", 0, 1), ("lamp", 0, 1)],
    "dining room": [("table", 1, 1), ("chair", 2, 4), ("plant", 0, 1), ("cabinet", 0, 1)],
    "office": [("table", 1, 1), ("chair", 1, 1), ("cabinet", 0, 1), ("plant", 0, 1)],
    "hallway": [("plant", 0, 1), ("cabinet", 0, 1)],
}
KIND_ORDER = ["kitchen", "bedroom", "dining room", "office", "bedroom", "hallway"]
FLOORS = {"bathroom": (200, 205, 210), "kitchen": (170, 160, 150), "default": (150, 110, 75)}
WALL_COLORS = [(235, 230, 220), (220, 225, 215), (210, 220, 230), (240, 225, 205), (225, 215, 225)]
TV_STAND_WORDS = ("television", "chest", "dresser", "lower cabinet")  # cabinets a TV may stand on ...
TV_STAND_EXCLUDED = ("freezer", "corner")  # ... but not a chest freezer or a corner cabinet
MAX_SIZE = {"table": 2.2, "couch": 2.6, "bed": 2.3, "cabinet": 2.0}  # keep furniture to apartment scale


@dataclass
class Wall:
    """An axis-aligned wall segment from `a` to `b` along one axis at fixed `at` on the other."""

    horizontal: bool  # runs along x (at fixed z) if True
    at: float
    a: float
    b: float
    doors: list[float]


def _split(rng: np.random.Generator, rects: list[tuple[float, float, float, float]], n: int,
           walls: list[Wall]) -> None:
    while len(rects) < n:
        rects.sort(key=lambda r: (r[2] - r[0]) * (r[3] - r[1]))
        x0, z0, x1, z1 = rects.pop()
        w, d = x1 - x0, z1 - z0
        along_x = w >= d  # split the longer side
        span = w if along_x else d
        if span < 2 * MIN_ROOM:
            rects.append((x0, z0, x1, z1))
            break
        first, last = (x0, x1) if along_x else (z0, z1)
        lo, hi = (z0, z1) if along_x else (x0, x1)
        cut = first + span * rng.uniform(0.35, 0.65)
        cut = _clear_of_doors(float(np.clip(cut, first + MIN_ROOM, last - MIN_ROOM)), first + MIN_ROOM,
                              last - MIN_ROOM, _doors_on(walls, along_x, (lo, hi)))
        if cut is None:
            rects.append((x0, z0, x1, z1))
            break
        door = float(rng.uniform(lo + 0.3 + DOOR_W / 2, hi - 0.3 - DOOR_W / 2))
        walls.append(Wall(not along_x, cut, lo, hi, [door]))
        if along_x:
            rects += [(x0, z0, cut, z1), (cut, z0, x1, z1)]
        else:
            rects += [(x0, z0, x1, cut), (x0, cut, x1, z1)]


def _doors_on(walls: list[Wall], along_x: bool, ends: tuple[float, float]) -> list[float]:
    """Door positions on the walls a new wall will end in: for a cut across x (a wall along z),
    the walls along x at its two ends, and the other way round."""
    return [d for w in walls if w.horizontal == along_x and any(abs(w.at - e) < 1e-9 for e in ends)
            for d in w.doors]


def _clear_of_doors(cut: float, lo: float, hi: float, doors: list[float]) -> float | None:
    """The position nearest `cut` within [lo, hi] that keeps DOOR_CLEAR from every doorway's edge
    (a wall ending inside an opening splits the doorway, which left half of it narrower than the
    robot), or None when there is none. `cut` itself when clear, so scenes without such a clash
    draw exactly as before."""
    bad = [(d - DOOR_W / 2 - DOOR_CLEAR, d + DOOR_W / 2 + DOOR_CLEAR) for d in doors]
    options = [c for c in (cut, *(e for span in bad for e in span))
               if lo <= c <= hi and not any(a < c < b for a, b in bad)]
    return min(options, key=lambda c: abs(c - cut)) if options else None


def _wall_meshes(walls: list[Wall], color: tuple[int, int, int], b: SceneBuilder) -> None:
    """Wall boxes with their doorway gaps, and a threshold of floor across each doorway."""
    h = WALL_T / 2
    for wall in walls:
        pieces, start = [], wall.a
        for d in sorted(wall.doors):
            pieces.append((start, d - DOOR_W / 2))
            start = d + DOOR_W / 2
            a0, a1, t0, t1 = d - DOOR_W / 2, d + DOOR_W / 2, wall.at - h - 0.01, wall.at + h + 0.01
            b.add(quad(a0, t0, a1, t1, 0.0, FLOORS["default"]) if wall.horizontal
                  else quad(t0, a0, t1, a1, 0.0, FLOORS["default"]))
        pieces.append((start, wall.b))
        for p0, p1 in pieces:
            if p1 - p0 < 0.01:
                continue
            length, mid = p1 - p0, (p0 + p1) / 2
            if wall.horizontal:
                b.add(transformed(box((length, WALL_H, WALL_T), color, bottom=False), mid, wall.at, 0.0))
            else:
                b.add(transformed(box((WALL_T, WALL_H, length), color, bottom=False), wall.at, mid, 0.0))


def _doors_of(walls: list[Wall]) -> list[tuple[float, float]]:
    return [((d, w.at) if w.horizontal else (w.at, d)) for w in walls for d in w.doors]


def _fits(rect: tuple[float, float, float, float], fp: tuple[float, float, float, float],
          taken: list[tuple[float, float, float, float]], doors: list[tuple[float, float]]) -> bool:
    x0, z0, x1, z1 = fp
    if x0 < rect[0] or z0 < rect[1] or x1 > rect[2] or z1 > rect[3]:
        return False
    m = 0.25  # keep a corridor between pieces
    if any(x0 < t[2] + m and x1 > t[0] - m and z0 < t[3] + m and z1 > t[1] - m for t in taken):
        return False
    return all(math.hypot(max(x0 - dx, 0, dx - x1), max(z0 - dz, 0, dz - z1)) >= 1.0 for dx, dz in doors)


def _place(rng: np.random.Generator, room: Room, model: Model, taken: list, doors: list,
           against_wall: bool) -> tuple[float, float, float] | None:
    """(x, z, yaw) for the model in the room: backed against a wall with its front (+z) to the room,
    or free-standing at any right angle; None if no fit."""
    x0, z0, x1, z1 = room.rect
    w, _, d = model.size_m
    for _ in range(40):
        if against_wall:
            side = int(rng.integers(4))  # the wall at z0, z1, x0, x1
            k = (0, 2, 1, 3)[side]  # the yaw that turns +z away from that wall
            fw, fd = (w, d) if k % 2 == 0 else (d, w)
            if side == 0:
                x, z = rng.uniform(x0 + fw / 2, max(x0 + fw / 2, x1 - fw / 2)), z0 + fd / 2 + 0.02
            elif side == 1:
                x, z = rng.uniform(x0 + fw / 2, max(x0 + fw / 2, x1 - fw / 2)), z1 - fd / 2 - 0.02
            elif side == 2:
                x, z = x0 + fw / 2 + 0.02, rng.uniform(z0 + fd / 2, max(z0 + fd / 2, z1 - fd / 2))
            else:
                x, z = x1 - fw / 2 - 0.02, rng.uniform(z0 + fd / 2, max(z0 + fd / 2, z1 - fd / 2))
        else:
            k = int(rng.integers(4))
            fw, fd = (w, d) if k % 2 == 0 else (d, w)
            x, z = rng.uniform(x0 + 1.0, x1 - 1.0), rng.uniform(z0 + 1.0, z1 - 1.0)
        fp = (x - fw / 2, z - fd / 2, x + fw / 2, z + fd / 2)
        if _fits(room.rect, fp, taken, doors):
            taken.append(fp)
            return float(x), float(z), float(k * math.pi / 2)
    return None


def _stands_for(tv: Model, cabinets: list[Model]) -> list[Model]:
    """Cabinets a TV can stand on: a TV cabinet, a chest, a dresser or a low cabinet, wider and
    deeper than the TV, whose top (or the niche of a TV cabinet) is at 0.4-0.9 m, so the screen is
    near a robot camera's height as in a home."""
    def named(c: Model) -> bool:
        name = c.name.lower()
        return any(w in name for w in TV_STAND_WORDS) and not any(w in name for w in TV_STAND_EXCLUDED)

    return [c for c in cabinets if named(c) and c.elevation_m == 0 and c.size_m[0] >= tv.size_m[0] + 0.1
            and c.size_m[2] >= tv.size_m[2] and 0.4 <= (c.top_m or c.size_m[1]) <= 0.9]


def generate_scene(seed: int, catalogue: list[Model], n_rooms: int | None = None) -> Scene:
    """A furnished apartment; the same seed and catalogue give the same scene."""
    rng = np.random.default_rng(seed)
    by_cat: dict[str, list[Model]] = {}
    for m in sorted(catalogue, key=lambda m: m.id):
        if max(m.size_m[0], m.size_m[2]) <= MAX_SIZE.get(m.category, 1.6) and m.size_m[1] <= 2.2:
            by_cat.setdefault(m.category, []).append(m)
    n = int(n_rooms if n_rooms is not None else rng.integers(3, 9))
    width, depth = float(rng.uniform(7.0, 13.0)), float(rng.uniform(6.0, 10.0))
    walls = [Wall(True, 0.0, 0.0, width, []), Wall(True, depth, 0.0, width, []),
             Wall(False, 0.0, 0.0, depth, []), Wall(False, width, 0.0, depth, [])]
    rects: list[tuple[float, float, float, float]] = [(0.0, 0.0, width, depth)]
    _split(rng, rects, n, walls)
    rects.sort(key=lambda r: -(r[2] - r[0]) * (r[3] - r[1]))
    kinds = ["living room"] + [KIND_ORDER[i % len(KIND_ORDER)] for i in range(len(rects) - 2)] + ["bathroom"]
    kinds = kinds[: len(rects)]
    b = SceneBuilder()
    h = WALL_T / 2
    doors = _doors_of(walls)
    wall_color = WALL_COLORS[int(rng.integers(len(WALL_COLORS)))]
    next_id = 1
    for i, (r, kind) in enumerate(zip(rects, kinds, strict=True)):
        room = Room(i, kind, (r[0] + h, r[1] + h, r[2] - h, r[3] - h))
        b.rooms.append(room)
        b.add(quad(*room.rect, 0.0, FLOORS.get(kind, FLOORS["default"])))
        b.add(quad(*room.rect, WALL_H, (245, 245, 245)))
        taken: list[tuple[float, float, float, float]] = []
        for cat, lo, hi in ROOM_PRIORS[kind]:
            options = by_cat.get(cat, [])
            for _ in range(int(rng.integers(lo, hi + 1)) if options else 0):
                model = options[int(rng.integers(len(options)))]
                stands = _stands_for(model, by_cat.get("cabinet", [])) if cat == "tv" and not model.elevation_m else []
                stand = stands[int(rng.integers(len(stands)))] if stands else None
                spot = _place(rng, room, stand or model, taken, doors, against_wall=cat not in ("table",))
                if spot is None:
                    continue
                x, z, yaw = spot
                y = min(model.elevation_m, WALL_H - model.size_m[1])  # wall-mounted pieces hang at theirs
                if stand is not None:  # the TV on its stand, centred, facing the same way
                    b.add(transformed(load_model(stand), x, z, yaw), next_id)
                    b.objects.append(SceneObject(next_id, "cabinet", stand.name, stand.id, i, (x, 0.0, z), yaw,
                                                 stand.size_m))
                    next_id += 1
                    y = stand.top_m or stand.size_m[1]
                b.add(transformed(load_model(model), x, z, yaw, y), next_id)
                b.objects.append(SceneObject(next_id, cat, model.name, model.id, i, (x, y, z), yaw, model.size_m))
                next_id += 1
    _wall_meshes(walls, wall_color, b)
    return b.build(f"gen-{seed}", WALL_H)
