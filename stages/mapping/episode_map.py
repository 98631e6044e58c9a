"""What the mapper leaves of an episode for its top-down picture (`pipeline.evaluation.pictures`):
the obstacle and explored layers cropped to what the episode touched, and the path the robot drove
(the poses of the frames it folded, thinned), as `RUN/maps/INDEX.npz`.

The file holds `obstacles` and `explored` (bool, rows grow with world +z, columns with +x),
`extent` (world x0, x1, z0, z1 of the crop's outer edges), `path` (N x 3: x, z, yaw of the frames
folded, a pose kept when it moved `PATH_STEP_M` or turned `PATH_TURN_RAD` from the last kept one,
the last pose always), `index` and `episode`. A restarted or swapped mapper writes the file again:
the last dump of an episode wins, as for objects.jsonl.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from stages.mapping.obstacle_map import ObstacleMap

PATH_STEP_M = 0.05
PATH_TURN_RAD = math.radians(10)
MARGIN_PX = 10


class PathTrack:
    """The poses an episode passed through, thinned (x, z, yaw)."""

    def __init__(self) -> None:
        self.kept: list[tuple[float, float, float]] = []
        self.last: tuple[float, float, float] | None = None

    def add(self, pose: np.ndarray) -> None:
        p = (float(pose[0]), float(pose[1]), float(pose[2]))
        self.last = p
        if self.kept:
            x, z, yaw = self.kept[-1]
            turn = abs((p[2] - yaw + math.pi) % (2 * math.pi) - math.pi)
            if math.hypot(p[0] - x, p[1] - z) < PATH_STEP_M and turn < PATH_TURN_RAD:
                return
        self.kept.append(p)

    def array(self) -> np.ndarray:
        pts = list(self.kept)
        if self.last is not None and (not pts or pts[-1] != self.last):
            pts.append(self.last)  # where it stopped
        return np.asarray(pts, np.float32).reshape(-1, 3)


def crop(m: ObstacleMap, path: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float, float]]:
    """The obstacle and explored layers cut to the cells either marks and the path, with a margin."""
    cfg = m.cfg
    used = m.obstacles | m.explored
    rows, cols = np.nonzero(used.any(axis=1))[0], np.nonzero(used.any(axis=0))[0]
    rs, cs = list(rows[[0, -1]]) if len(rows) else [], list(cols[[0, -1]]) if len(cols) else []
    if len(path):
        pr, pc = cfg.world_to_px(path[:, 0], path[:, 1])
        rs += [int(pr.min()), int(pr.max())]
        cs += [int(pc.min()), int(pc.max())]
    if not rs:
        rs = cs = [cfg.centre_px]
    n = cfg.size_px
    r0, r1 = max(0, min(rs) - MARGIN_PX), min(n, max(rs) + 1 + MARGIN_PX)
    c0, c1 = max(0, min(cs) - MARGIN_PX), min(n, max(cs) + 1 + MARGIN_PX)
    x0, z0 = cfg.px_to_world(r0, c0)
    x1, z1 = cfg.px_to_world(r1, c1)
    half = 0.5 / cfg.px_per_m  # px_to_world gives cell centres: the crop's outer edges are half a cell out
    return (m.obstacles[r0:r1, c0:c1].copy(), m.explored[r0:r1, c0:c1].copy(),
            (x0 - half, x1 - half, z0 - half, z1 - half))


def write_episode_map(run_dir: Path, index: int, episode: str, m: ObstacleMap, track: PathTrack) -> Path:
    path = track.array()
    obstacles, explored, extent = crop(m, path)
    out = run_dir / "maps" / f"{index}.npz"
    out.parent.mkdir(exist_ok=True)
    np.savez_compressed(out, obstacles=obstacles, explored=explored, extent=np.asarray(extent), path=path,
                        index=np.int64(index), episode=np.str_(episode))
    return out
