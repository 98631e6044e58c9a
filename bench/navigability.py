"""How much of what the mapper calls navigable the simulator blocks: per obstacle band, on frames
along a path through generated apartments (seeds 11, 23, 37), against the sim's own navigability.

    python -m bench.navigability [--json]

precision: of the explored cells the map marks navigable, the share the sim's grid also frees (what
the planner would not drive into); recall: of the explored cells the sim frees, the share the map
marks navigable (what the planner may use).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from bench.mapping_timing import _scene, rendered_path
from pipeline.textable import table
from stages.mapping.obstacle_map import MapConfig, ObstacleMap

SEEDS = (11, 23, 37)
BANDS = (0.61, 0.15)  # VLFM's start of the band, and the agent graph's


def band_precision(seed: int, min_height: float) -> dict[str, float]:
    _, grid = _scene(seed)
    cam, frames = rendered_path(seed)
    m = ObstacleMap(MapConfig(min_obstacle_height=min_height))
    for pose, depth in frames:
        m.update(depth, pose, cam.hfov_deg, cam.camera_height, cam.min_depth, cam.max_depth)
    rows, cols = np.nonzero(m.explored)
    xs, zs = m.px_to_world(rows, cols)
    gr = np.floor((zs - grid.origin[1]) / grid.resolution).astype(int)
    gc = np.floor((xs - grid.origin[0]) / grid.resolution).astype(int)
    inside = (gr >= 0) & (gr < grid.free.shape[0]) & (gc >= 0) & (gc < grid.free.shape[1])
    sim_free = np.zeros(len(rows), bool)
    sim_free[inside] = grid.free[gr[inside], gc[inside]]
    nav = m.navigable[rows, cols]
    return {"precision": float((nav & sim_free).sum() / max(1, nav.sum())),
            "recall": float((nav & sim_free).sum() / max(1, sim_free.sum())),
            "blocked_share": float((nav & ~sim_free).sum() / max(1, nav.sum()))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    results = [{"name": f"band.{band}", "seed": seed, "min_height_m": band, **band_precision(seed, band)}
               for band in BANDS for seed in SEEDS]
    if args.json:
        print(json.dumps({"bench": "navigability", "results": results}))
        return
    print(table(results, [("seed", "seed", "d"), ("min_height_m", "band from m", ".2f"),
                          ("precision", "precision", ".3f"), ("recall", "recall", ".3f"),
                          ("blocked_share", "blocked in sim", ".1%")]))


if __name__ == "__main__":
    main()
