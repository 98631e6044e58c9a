"""Rendering benchmark: frames per second of the CPU renderer on a generated apartment.

    python -m bench.render [--json] [--frames N]

For 640x480, 320x240 and 160x120, with 1 and 2 ray-casting threads, RGB-D alone and RGB-D plus
instance and category masks, at random navigable poses; plus the scene's build time (generation,
model loading) and its navigability grid's. Reports the median frame time as fps.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from bench.stats import machine, table
from pipeline.errors import UserError
from stages.sim.assets.catalogue import load_catalogue
from stages.sim.kinematics import Pose
from stages.sim.render import CameraConfig, Renderer
from stages.sim.scenegen import generate_scene
from stages.sim.scenes import navgrid_of

RESOLUTIONS = ((640, 480), (320, 240), (160, 120))
SEED = 3


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.render", description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--frames", type=int, default=40, help="frames per case (default 40)")
    args = ap.parse_args(argv)
    if args.frames < 3:
        print("bench.render: --frames must be at least 3", file=sys.stderr)
        return 2
    try:
        catalogue = load_catalogue()
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    scene = generate_scene(SEED, catalogue)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    grid = navgrid_of(scene)
    nav_s = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    rows, cols = np.nonzero(grid.free)
    poses = []
    for i in rng.integers(len(rows), size=args.frames):
        x, z = grid.centre(int(rows[i]), int(cols[i]))
        poses.append(Pose(x, z, float(rng.uniform(-math.pi, math.pi)), -0.3))
    results = []
    for w, h in RESOLUTIONS:
        for threads in (1, 2):
            r = Renderer(scene, CameraConfig(w, h), threads=threads)
            r.render(poses[0])  # warm-up
            for masks in (False, True):
                times = []
                for p in poses:
                    a = time.perf_counter()
                    r.render(p, masks=masks)
                    times.append(time.perf_counter() - a)
                med = float(np.median(times))
                results.append({"name": f"{w}x{h}.{threads}t.{'rgbd+masks' if masks else 'rgbd'}", "width": w,
                                "height": h, "threads": threads, "outputs": "rgbd+masks" if masks else "rgbd",
                                "fps": 1.0 / med, "p50_ms": med * 1e3,
                                "p95_ms": float(np.percentile(times, 95)) * 1e3})
    extra = {"scene_build_s": build_s, "navgrid_s": nav_s, "triangles": len(scene.triangles),
             "objects": len(scene.objects), "rooms": len(scene.rooms)}
    if args.json:
        print(json.dumps({"bench": "render", "machine": machine(), "frames_per_case": args.frames,
                          "results": results, **extra}, indent=1))
        return 0
    m = machine()
    print(f"render benchmark: scene gen-{SEED} ({extra['rooms']} rooms, {extra['objects']} objects, "
          f"{extra['triangles']} triangles) built in {build_s:.2f} s, navigability in {nav_s:.2f} s; "
          f"{args.frames} frames per case; {m['cpus']} CPUs ({m['cpu']})")
    print(table(results, [("width", "width", "d"), ("height", "height", "d"), ("threads", "threads", "d"),
                          ("outputs", "outputs", ""), ("fps", "fps", ".1f"), ("p50_ms", "p50 ms", ".1f"),
                          ("p95_ms", "p95 ms", ".1f")]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
