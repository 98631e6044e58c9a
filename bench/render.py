"""Rendering benchmark: frames per second of the CPU renderer on a generated apartment.

    python -m bench.render [--json] [--frames N] [--shading flat|lit|both] [--no-build]
    python -m bench.render --png docs/render_flat_vs_lit.png   # the same view before and after

For 640x480, 320x240 and 160x120, with 1 and 2 ray-casting threads, RGB-D alone and RGB-D plus
instance and category masks, at random navigable poses; with `both` (the default) the original
flat shading and the lit one run side by side, frame by frame on the same poses, so the ratio is
measured under the same load. Plus the scene's build time (generation, model loading), its
navigability grid's, and the lit renderer's bake (stages.sim.lighting) for the benchmark scene and
the largest `val` scene. Reports the median frame time as fps and the p95.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits

from bench.stats import machine, table
from pipeline.errors import UserError
from stages.common.navgrid import NavGrid
from stages.sim.assets.catalogue import load_catalogue
from stages.sim.kinematics import Pose
from stages.sim.lighting import baked
from stages.sim.render import FLAT, LIT, CameraConfig, Renderer
from stages.sim.scene import Scene
from stages.sim.scenegen import generate_scene
from stages.sim.scenes import navgrid_of

RESOLUTIONS = ((640, 480), (320, 240), (160, 120))
SEED = 3
BUILD_SEEDS = (2026,)  # the largest scene of data/objectnav/val (595k triangles)
SHADINGS = {"flat": FLAT, "lit": LIT}


def build_times(seed: int, catalogue: list) -> dict:
    """Scene generation and the lit bake of one scene, in seconds."""
    t0 = time.perf_counter()
    scene = generate_scene(seed, catalogue)
    build = time.perf_counter() - t0
    t0 = time.perf_counter()
    lit = baked(scene)
    bake = time.perf_counter() - t0
    return {"name": f"build.gen-{seed}", "scene": f"gen-{seed}", "triangles": len(scene.triangles),
            "lit_triangles": len(lit.triangles), "scene_build_s": build, "bake_s": bake, "total_s": build + bake}


def before_after(scene: Scene, grid: NavGrid, path: str, category: str = "couch") -> Pose:
    """Write the same view, flat (left) and lit (right), at 640x480: the first `category` object
    seen from the navigable cell nearest 2.5 m away. Returns the pose."""
    import cv2

    obj = (scene.objects_of(category) or scene.objects)[0]
    rows, cols = np.nonzero(grid.free)
    xs, zs = grid.centre(rows, cols)
    ox, _, oz = obj.position
    i = int(np.argmin(np.abs(np.hypot(xs - ox, zs - oz) - 2.5)))
    pose = Pose(float(xs[i]), float(zs[i]), math.atan2(-(ox - xs[i]), -(oz - zs[i])), -0.1)
    cam = CameraConfig(640, 480)
    images = [Renderer(scene, cam, shading=SHADINGS[s]).render(pose, masks=False).rgb for s in ("flat", "lit")]
    cv2.imwrite(path, cv2.cvtColor(np.concatenate(images, axis=1), cv2.COLOR_RGB2BGR))
    return pose


def frame_times(scene: Scene, poses: list[Pose], shadings: tuple[str, ...]) -> list[dict]:
    """Median and p95 frame time per resolution, thread count and outputs; shadings interleaved
    frame by frame. BLAS is held to one thread, as a one-thread stage's process has it
    (pipeline.stage_process): an idle BLAS thread spins for a while after a matmul and takes the
    core a second ray-casting thread needs."""
    results = []
    with threadpool_limits(limits=1, user_api="blas"):
        for w, h in RESOLUTIONS:
            for threads in (1, 2):
                rs = {s: Renderer(scene, CameraConfig(w, h), threads=threads, shading=SHADINGS[s]) for s in shadings}
                for r in rs.values():
                    r.render(poses[0])  # warm-up
                for masks in (False, True):
                    times: dict[str, list[float]] = {s: [] for s in shadings}
                    for p in poses:  # interleaved: the same load for both
                        for s, r in rs.items():
                            a = time.perf_counter()
                            r.render(p, masks=masks)
                            times[s].append(time.perf_counter() - a)
                    outputs = "rgbd+masks" if masks else "rgbd"
                    for s in shadings:
                        med = float(np.median(times[s]))
                        name = f"{w}x{h}.{threads}t.{outputs}" + ("" if s == "flat" else f".{s}")
                        row = {"name": name, "shading": s, "width": w, "height": h, "threads": threads,
                               "outputs": outputs, "fps": 1.0 / med, "p50_ms": med * 1e3,
                               "p95_ms": float(np.percentile(times[s], 95)) * 1e3}
                        if s != "flat" and "flat" in times:
                            row["p50_vs_flat"] = med / float(np.median(times["flat"]))
                            row["p95_vs_flat"] = row["p95_ms"] / (float(np.percentile(times["flat"], 95)) * 1e3)
                        results.append(row)
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.render", description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--frames", type=int, default=40, help="frames per case (default 40)")
    ap.add_argument("--shading", choices=("flat", "lit", "both"), default="both")
    ap.add_argument("--no-build", action="store_true", help="skip the bake of the largest val scene")
    ap.add_argument("--png", metavar="PATH", help="only write the same view flat and lit side by side to PATH")
    args = ap.parse_args(argv)
    if args.frames < 3:
        print("bench.render: --frames must be at least 3", file=sys.stderr)
        return 2
    try:
        catalogue = load_catalogue()
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    shadings = ("flat", "lit") if args.shading == "both" else (args.shading,)
    t0 = time.perf_counter()
    scene = generate_scene(SEED, catalogue)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    grid = navgrid_of(scene)
    nav_s = time.perf_counter() - t0
    if args.png:
        pose = before_after(scene, grid, args.png)
        print(f"{args.png}: scene gen-{SEED}, pose x={pose.x:.2f} z={pose.z:.2f} yaw={pose.yaw:.2f} "
              f"pitch={pose.pitch:.2f}, 640x480, flat (left) and lit (right)")
        return 0
    bake_s = None
    if "lit" in shadings:
        t0 = time.perf_counter()
        baked(scene)
        bake_s = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    rows, cols = np.nonzero(grid.free)
    poses = []
    for i in rng.integers(len(rows), size=args.frames):
        x, z = grid.centre(int(rows[i]), int(cols[i]))
        poses.append(Pose(x, z, float(rng.uniform(-math.pi, math.pi)), -0.3))
    results = frame_times(scene, poses, shadings)
    builds = [build_times(s, catalogue) for s in BUILD_SEEDS] if "lit" in shadings and not args.no_build else []
    results += builds
    extra = {"scene_build_s": build_s, "navgrid_s": nav_s, "bake_s": bake_s, "triangles": len(scene.triangles),
             "objects": len(scene.objects), "rooms": len(scene.rooms)}
    if args.json:
        print(json.dumps({"bench": "render", "machine": machine(), "frames_per_case": args.frames,
                          "results": results, **extra}, indent=1))
        return 0
    m = machine()
    bake = f", lit bake {bake_s:.2f} s" if bake_s is not None else ""
    print(f"render benchmark: scene gen-{SEED} ({extra['rooms']} rooms, {extra['objects']} objects, "
          f"{extra['triangles']} triangles) built in {build_s:.2f} s, navigability in {nav_s:.2f} s{bake}; "
          f"{args.frames} frames per case; {m['cpus']} CPUs ({m['cpu']})")
    frames = [r for r in results if "fps" in r]
    for r in frames:
        r.setdefault("p50_vs_flat", float("nan"))
    print(table(frames, [("width", "width", "d"), ("height", "height", "d"), ("threads", "threads", "d"),
                         ("outputs", "outputs", ""), ("shading", "shading", ""), ("fps", "fps", ".1f"),
                         ("p50_ms", "p50 ms", ".1f"), ("p95_ms", "p95 ms", ".1f"),
                         ("p50_vs_flat", "p50 / flat", ".2f")]))
    for b in builds:
        print(f"\nscene {b['scene']} ({b['triangles']} triangles, {b['lit_triangles']} after subdivision): "
              f"built in {b['scene_build_s']:.2f} s, baked in {b['bake_s']:.2f} s, {b['total_s']:.2f} s in all")
    return 0


if __name__ == "__main__":
    sys.exit(main())
