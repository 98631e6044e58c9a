"""Per-call timings of the map update and the frontier extraction on simulator frames (for a benchmark).

The frames come from a generated scene, rendered at poses along the shortest path between two far
apart free cells, looking along the path and to either side. Rendering happens before any timing.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import math
import time
from collections.abc import Iterator

import cv2
import numpy as np

from stages.common.navgrid import NavGrid
from stages.mapping.frontiers import extract_frontiers
from stages.mapping.obstacle_map import ObstacleMap
from stages.sim.kinematics import Pose, heading_to
from stages.sim.render import CameraConfig, Renderer
from stages.sim.scene import Scene

Frame = tuple[tuple[float, float, float, float], np.ndarray]  # ((x, z, yaw, pitch), depth)


def path_poses(seed: int = 11, step_m: float = 0.8,
               sweep: tuple[float, ...] = (-0.8, 0.0, 0.8)) -> list[tuple[float, float, float, float]]:
    """(x, z, yaw, pitch) every `step_m` along a path across scene `seed`, one per yaw offset in `sweep`."""
    _, grid = _scene(seed)
    rows, cols = np.nonzero(grid.free)
    a, b = grid.centre(int(rows[0]), int(cols[0])), grid.centre(int(rows[-1]), int(cols[-1]))
    path = grid.shortest_polyline(grid.distance_field([b]), a)
    poses = []
    for p, q in itertools.pairwise(path):
        length = math.hypot(q[0] - p[0], q[1] - p[1])
        yaw = heading_to(q[0] - p[0], q[1] - p[1])
        k = max(1, round(length / step_m))
        for t in np.arange(k) / k:
            x, z = p[0] + (q[0] - p[0]) * t, p[1] + (q[1] - p[1]) * t
            poses.extend((float(x), float(z), yaw + s, 0.0) for s in sweep)
    return poses


@functools.lru_cache(maxsize=4)
def _scene(seed: int) -> tuple[Scene, NavGrid]:
    from stages.sim.assets.catalogue import load_catalogue
    from stages.sim.scenegen import generate_scene
    from stages.sim.scenes import navgrid_of

    scene = generate_scene(seed, load_catalogue())
    return scene, navgrid_of(scene)


@functools.lru_cache(maxsize=8)
def rendered_path(seed: int = 11, width: int = 320, height: int = 240) -> tuple[CameraConfig, tuple[Frame, ...]]:
    """Depth frames along `path_poses(seed)` (cached)."""
    scene, _ = _scene(seed)
    cam = CameraConfig(width, height)
    renderer = Renderer(scene, cam, threads=1)
    frames = tuple((p, renderer.render(Pose(*p), masks=False).depth) for p in path_poses(seed))
    return cam, frames


@contextlib.contextmanager
def _cv2_threads(n: int | None) -> Iterator[None]:
    """cv2's thread count for a block (None: leave it). With 2 cores shared by other stages, 1 thread
    avoids cv2's worker threads waiting on each other (several times slower under full load)."""
    if n is None:
        yield
        return
    before = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


def _update(m: ObstacleMap, cam: CameraConfig, frame: Frame) -> None:
    m.update(frame[1], frame[0], cam.hfov_deg, cam.camera_height, cam.min_depth, cam.max_depth)


def time_map_update(n: int, seed: int = 11, width: int = 320, height: int = 240,
                    cv2_threads: int | None = None) -> list[float]:
    """Milliseconds per ObstacleMap.update (obstacles, navigable, explored) over `n` frames taken in
    turn along the path, on one 1000 x 1000 map that keeps accumulating."""
    cam, frames = rendered_path(seed, width, height)
    m = ObstacleMap()
    _update(m, cam, frames[0])  # warm-up
    out = []
    with _cv2_threads(cv2_threads):
        for i in range(n):
            t = time.perf_counter()
            _update(m, cam, frames[(i + 1) % len(frames)])
            out.append((time.perf_counter() - t) * 1e3)
    return out


@functools.lru_cache(maxsize=8)
def mapped_path(seed: int = 11, width: int = 320, height: int = 240) -> ObstacleMap:
    """A 1000 x 1000 map after every frame of `rendered_path` (cached; do not modify)."""
    cam, frames = rendered_path(seed, width, height)
    m = ObstacleMap()
    for f in frames:
        _update(m, cam, f)
    return m


def time_frontiers(n: int, seed: int = 11, width: int = 320, height: int = 240,
                   with_map_layers: bool = True, cv2_threads: int | None = None) -> list[float]:
    """Milliseconds per extract_frontiers on the map of `mapped_path`. With `with_map_layers` the
    call passes the map's navigable layer and explored box, as a navigator would; without, the
    function derives both from the bare explored and obstacle arrays."""
    m = mapped_path(seed, width, height)
    kw = {"navigable": m.navigable, "bbox": m.explored_bbox} if with_map_layers else {}
    extract_frontiers(m.explored, m.obstacles, m.cfg, **kw)  # warm-up
    out = []
    with _cv2_threads(cv2_threads):
        for _ in range(n):
            t = time.perf_counter()
            extract_frontiers(m.explored, m.obstacles, m.cfg, **kw)
            out.append((time.perf_counter() - t) * 1e3)
    return out


if __name__ == "__main__":
    m = mapped_path()
    print(f"frames {len(rendered_path()[1])}, explored {int(m.explored.sum())} px, "
          f"frontiers {len(extract_frontiers(m.explored, m.obstacles, m.cfg))}")
    for threads in (None, 1):
        mu, fr = time_map_update(200, cv2_threads=threads), time_frontiers(200, cv2_threads=threads)
        fr_bare = time_frontiers(200, with_map_layers=False, cv2_threads=threads)
        print(f"cv2 threads {threads or cv2.getNumThreads()}: "
              f"map update 320x240 -> 1000x1000 median {np.median(mu):.2f} ms (p90 {np.percentile(mu, 90):.2f}); "
              f"frontiers 1000x1000 median {np.median(fr):.2f} ms with map layers, {np.median(fr_bare):.2f} ms bare")
