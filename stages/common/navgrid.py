"""A top-down navigability grid (5 cm cells) and geodesic distances on it by fast marching.

The grid is what every other part agrees on: kinematics refuses motion into non-navigable cells,
episodes take their start and goal distances from it, metrics measure DTG on it. `free` is already
eroded by the robot's radius, so the robot is a point on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import skfmm

RESOLUTION_M = 0.05


@dataclass
class NavGrid:
    free: np.ndarray  # bool [rows (z), cols (x)], True where the robot's centre may be
    origin: tuple[float, float]  # world (x, z) of the corner of cell (0, 0)
    resolution: float = RESOLUTION_M
    floor_y: float = 0.0

    def cell(self, x: float, z: float) -> tuple[int, int]:
        return (int(np.floor((z - self.origin[1]) / self.resolution)),
                int(np.floor((x - self.origin[0]) / self.resolution)))

    def centre(self, row: int, col: int) -> tuple[float, float]:
        """World (x, z) of a cell's centre."""
        return (self.origin[0] + (col + 0.5) * self.resolution, self.origin[1] + (row + 0.5) * self.resolution)

    def inside(self, row: int, col: int) -> bool:
        return 0 <= row < self.free.shape[0] and 0 <= col < self.free.shape[1]

    def navigable(self, x: float, z: float) -> bool:
        r, c = self.cell(x, z)
        return self.inside(r, c) and bool(self.free[r, c])

    def distance_field(self, targets: list[tuple[float, float]]) -> np.ndarray:
        """Geodesic distance (m) from every cell to the nearest target point; inf where unreachable.

        Fast marching (scikit-fmm) masked to the free space, so obstacles are walls, not costs.
        """
        phi = np.ones(self.free.shape)
        for x, z in targets:
            r, c = self.cell(x, z)
            if self.inside(r, c):
                phi[r, c] = -1.0
        if not (phi < 0).any():
            return np.full(self.free.shape, np.inf)
        masked = np.ma.MaskedArray(phi, mask=~self.free)
        try:
            d = skfmm.distance(masked, dx=self.resolution)
        except ValueError:  # every target is inside an obstacle
            return np.full(self.free.shape, np.inf)
        out = np.asarray(np.ma.filled(d, np.inf), dtype=np.float64)  # unmasked when nothing is blocked
        out[~self.free] = np.inf
        # skfmm measures from the zero contour, half a cell out from each target cell's centre.
        out = np.where(np.isfinite(out), out + self.resolution / 2, np.inf)
        for x, z in targets:
            r, c = self.cell(x, z)
            if self.inside(r, c) and self.free[r, c]:
                out[r, c] = 0.0
        return out

    def distance_at(self, field: np.ndarray, x: float, z: float) -> float:
        r, c = self.cell(x, z)
        return float(field[r, c]) if self.inside(r, c) else float("inf")

    def geodesic(self, a: tuple[float, float], targets: list[tuple[float, float]]) -> float:
        return self.distance_at(self.distance_field(targets), *a)

    def path(self, field: np.ndarray, start: tuple[float, float],
             max_steps: int = 100_000) -> list[tuple[float, float]]:
        """Steepest descent on a distance field from `start` to its zero: cell centres, start first."""
        r, c = self.cell(*start)
        if not self.inside(r, c) or not np.isfinite(field[r, c]):
            return []
        pts = [start]
        offsets = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]
        for _ in range(max_steps):
            if field[r, c] == 0.0:
                break
            best, nxt = field[r, c], None
            for dr, dc in offsets:
                rr, cc = r + dr, c + dc
                if not self.inside(rr, cc) or field[rr, cc] >= best:
                    continue
                if dr and dc and not (self.free[r + dr, c] and self.free[r, c + dc]):
                    continue  # no cutting between two blocked cells' corners
                best, nxt = field[rr, cc], (rr, cc)
            if nxt is None:
                break
            r, c = nxt
            pts.append(self.centre(r, c))
        return pts

    def line_of_sight(self, a: tuple[float, float], b: tuple[float, float], clearance: float = 0.02) -> bool:
        """True if the straight segment a-b, widened by `clearance` on both sides, stays on navigable
        cells (sampled every tenth of a cell), so a robot tracking it with centimetre error does too."""
        length = float(np.hypot(b[0] - a[0], b[1] - a[1]))
        n = max(1, int(np.ceil(length / (self.resolution / 10))))
        t = np.linspace(0.0, 1.0, n + 1)
        xs, zs = a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t
        if length > 0:
            nx, nz = -(b[1] - a[1]) / length * clearance, (b[0] - a[0]) / length * clearance
            xs, zs = np.concatenate([xs, xs + nx, xs - nx]), np.concatenate([zs, zs + nz, zs - nz])
        rows = np.floor((zs - self.origin[1]) / self.resolution).astype(int)
        cols = np.floor((xs - self.origin[0]) / self.resolution).astype(int)
        ok = (rows >= 0) & (rows < self.free.shape[0]) & (cols >= 0) & (cols < self.free.shape[1])
        return bool(ok.all() and self.free[rows, cols].all())

    def shortest_polyline(self, field: np.ndarray, start: tuple[float, float],
                          clearance: float = 0.02) -> list[tuple[float, float]]:
        """The descent path pulled taut: from each corner, the path is followed as far as it stays
        in sight (the segment widened by `clearance` on free cells), so the result is the straight
        segments a robot would drive, not a staircase of cells.

        How far is found by doubling the step along the path, then bisecting: O(log n) sight checks
        per corner. (Scanning back from the end for the farthest point in sight, as before, made
        O(n) checks per corner: measured 1-5 s on long winding paths in a 30-episode run, and 400 s
        on a synthetic serpentine, long enough for the supervisor to take the stage as hung.)
        Every segment returned was checked, whatever the sight line does between the probes.
        """
        cells = self.path(field, start)
        if len(cells) < 3:
            return cells
        last = len(cells) - 1
        out = [cells[0]]
        i = 0
        while i < last:
            if self.line_of_sight(cells[i], cells[last], clearance):
                out.append(cells[last])
                break
            seen, step = i + 1, 1  # the next cell is taken in any case: neighbours on the descent
            blocked = last
            while seen + step < last:
                if not self.line_of_sight(cells[i], cells[seen + step], clearance):
                    blocked = seen + step
                    break
                seen, step = seen + step, step * 2
            while blocked - seen > 1:
                mid = (seen + blocked) // 2
                if self.line_of_sight(cells[i], cells[mid], clearance):
                    seen = mid
                else:
                    blocked = mid
            out.append(cells[seen])
            i = seen
        return out
