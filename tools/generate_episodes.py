"""ObjectNav episodes over generated apartments, in habitat-lab's format.

    python -m tools.generate_episodes --seed S --scenes N --episodes-per-scene K --out DIR [--split NAME]

Targets are HM3D's six categories. A goal's view points are the navigable cells within 1 m of the
object's footprint (no visibility test: a stand-in for Habitat's view points, which also require
the object in view). Starts are navigable cells whose geodesic distance to the nearest view point
lies in 1.5-20 m, drawn to spread like HM3D's (most between 2 and 15 m).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from pipeline.errors import UserError
from stages.common.navgrid import NavGrid
from stages.sim.assets.catalogue import load_catalogue
from stages.sim.episodes import Episode, Goal, ViewPoint, write_split, yaw_quaternion
from stages.sim.scene import Scene, SceneObject
from stages.sim.scenes import load_scene, navgrid_of, scene_id_for

TARGETS = ("chair", "couch", "bed", "toilet", "tv", "plant")
VIEW_RADIUS_M = 1.0


def footprint(o: SceneObject) -> tuple[float, float, float, float]:
    w, _, d = o.size
    if round(o.yaw / (math.pi / 2)) % 2:
        w, d = d, w
    x, _, z = o.position
    return x - w / 2, z - d / 2, x + w / 2, z + d / 2


def view_points(grid: NavGrid, o: SceneObject, stride: int = 2) -> list[tuple[float, float]]:
    x0, z0, x1, z1 = footprint(o)
    r0, c0 = grid.cell(x0 - VIEW_RADIUS_M, z0 - VIEW_RADIUS_M)
    r1, c1 = grid.cell(x1 + VIEW_RADIUS_M, z1 + VIEW_RADIUS_M)
    out = []
    for r in range(max(r0, 0), min(r1 + 1, grid.free.shape[0]), stride):
        for c in range(max(c0, 0), min(c1 + 1, grid.free.shape[1]), stride):
            if not grid.free[r, c]:
                continue
            x, z = grid.centre(r, c)
            if math.hypot(max(x0 - x, 0, x - x1), max(z0 - z, 0, z - z1)) <= VIEW_RADIUS_M:
                out.append((x, z))
    return out


def goals_for(scene: Scene, grid: NavGrid, category: str) -> list[Goal]:
    goals = []
    for o in scene.objects_of(category):
        vps = view_points(grid, o)
        if vps:
            goals.append(Goal([o.position[0], 0.0, o.position[2]], o.object_id, o.name, category,
                              str(o.room_id), scene.rooms[o.room_id].kind,
                              [ViewPoint([x, grid.floor_y, z], yaw_quaternion(0.0)) for x, z in vps]))
    return goals


def sample_start(rng: np.random.Generator, grid: NavGrid, field: np.ndarray) -> tuple[float, float, float] | None:
    rows, cols = np.nonzero(grid.free & np.isfinite(field) & (field >= 1.5) & (field <= 20.0))
    if rows.size == 0:
        return None
    for _ in range(200):
        i = int(rng.integers(rows.size))
        d = float(field[rows[i], cols[i]])
        if 2.0 <= d <= 15.0 or rng.random() < 0.25:
            x, z = grid.centre(int(rows[i]), int(cols[i]))
            return x, z, d
    return None


def generate(seed: int, scenes: int, per_scene: int) -> list[Episode]:
    catalogue = load_catalogue()
    episodes = []
    for i in range(scenes):
        scene_id = scene_id_for(seed * 1000 + i)
        scene = load_scene(scene_id, catalogue)
        grid = navgrid_of(scene)
        rng = np.random.default_rng([seed, i])
        by_cat = {c: g for c in TARGETS if (g := goals_for(scene, grid, c))}
        fields = {c: grid.distance_field([(v.position[0], v.position[2]) for g in gs for v in g.view_points])
                  for c, gs in by_cat.items()}
        cats = sorted(by_cat)
        k = 0
        for _ in range(per_scene * 5):
            if k == per_scene or not cats:
                break
            cat = cats[int(rng.integers(len(cats)))]
            start = sample_start(rng, grid, fields[cat])
            if start is None:
                continue
            x, z, d = start
            eu = min(math.hypot(g.position[0] - x, g.position[2] - z) for g in by_cat[cat])
            episodes.append(Episode(f"{i}-{k}", scene_id, [x, grid.floor_y, z],
                                    yaw_quaternion(float(rng.uniform(-math.pi, math.pi))), cat, round(d, 4),
                                    round(eu, 4), by_cat[cat]))
            k += 1
    return episodes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.generate_episodes", description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--scenes", type=int, required=True)
    ap.add_argument("--episodes-per-scene", type=int, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--split", default="val")
    args = ap.parse_args(argv)
    try:
        if args.scenes < 1 or args.episodes_per_scene < 1:
            raise UserError("--scenes and --episodes-per-scene must be at least 1")
        eps = generate(args.seed, args.scenes, args.episodes_per_scene)
        if not eps:
            raise UserError(f"seed {args.seed}: no episode could be made (no target object with a reachable "
                            "view point)")
        path = write_split(args.out, args.split, eps, list(TARGETS))
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    d = np.array([e.geodesic_distance for e in eps])
    print(f"{len(eps)} episodes in {args.scenes} scenes -> {path}; geodesic start distance m: "
          f"p10 {np.percentile(d, 10):.1f}, p50 {np.median(d):.1f}, p90 {np.percentile(d, 90):.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
