"""The live view saved as a Rerun recording (`--view FILE.rrd`): the same channels as the Foxglove view,
logged with Rerun's types (the image with its boxes, the map with the frontiers, goal, path and pose
drawn on it, the depth), on a `sim` timeline (seconds of sim time) beside Rerun's own log time.
Rerun is an optional extra (`pip install .[view]`): imported only here."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from stages.record.convert import field_of, occupancy

TARGET, OTHER = (255, 50, 50), (50, 230, 80)


def layout(map_bounds: tuple[float, float, float, float] | None = None) -> rrb.Blueprint:
    """The file's default layout: the camera with its boxes and the depth, the map with what is drawn on it
    (`map_bounds`: the part of the map image shown, x0, x1, y0, y1 in pixels), each stage's rate; the side
    panels folded, so the views get the window."""
    bounds = None if map_bounds is None else rrb.VisualBounds2D(x_range=map_bounds[:2], y_range=map_bounds[2:])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial2DView(origin="camera/rgb", name="camera: RGB and detections"),
                         rrb.Spatial2DView(origin="camera/depth", name="depth"), row_shares=[3, 2]),
            rrb.Spatial2DView(origin="map/occupancy", visual_bounds=bounds,
                              name="map: frontiers (blue), path (orange), goal (magenta), robot (yellow)"),
            rrb.TimeSeriesView(origin="timing", name="achieved Hz per stage"),
            column_shares=[4, 4, 3]),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed"))


def central_bounds(size: int) -> tuple[float, float, float, float]:
    """The central half of a map image `size` pixels a side (the mapper's map is centred on the start: at its
    20 px/m, 12.5 m each way), as the map view's x0, x1, y0, y1."""
    return size / 4, 3 * size / 4, size / 4, 3 * size / 4


class RerunFile:
    """A Rerun recording stream saving to `path`; `log(kind, channel, arrays, meta, sim_time)` per message."""

    def __init__(self, path: str, application: str = "rtnav", map_size: int | None = None):
        """`map_size`: the map image's side in pixels, if known: the map view opens on its central half."""
        self.rec = rr.RecordingStream(application)
        # the layout goes with the file's start (a blueprint sent later is lost by `rerun rrd split`)
        self.rec.save(path, default_blueprint=layout(None if map_size is None else central_bounds(map_size)))
        self.map: dict[str, Any] = {}  # the newest map's geometry: (origin_xz, px_per_m, size)

    def _px(self, pts: np.ndarray) -> np.ndarray | None:
        """World (x, z) points as pixels of the newest map image (as `occupancy` lays it out)."""
        if not self.map:
            return None
        (ox, oz), ppm, size = self.map["origin_xz"], self.map["px_per_m"], self.map["size"]
        c = (np.asarray(pts)[:, 0] - ox) * ppm + size // 2
        r = (np.asarray(pts)[:, 1] - oz) * ppm + size // 2
        return np.stack([size - 1 - r, size - 1 - c], axis=1)  # world frame x = -z (columns), y = -x (rows)

    def log(self, kind: str, channel: str, arrays: Mapping[str, np.ndarray], meta: Any, sim_time: float) -> None:
        rec = self.rec
        rec.set_time("sim", duration=float(sim_time))
        if kind in ("obs", "frames") and "rgb" in arrays:
            rec.log("camera/rgb", rr.Image(arrays["rgb"]))  # one camera: the boxes are drawn on it
            if "depth" in arrays:
                rec.log("camera/depth", rr.DepthImage(arrays["depth"], meter=1.0))
        elif kind == "detections":
            n = int(field_of(meta, "n", 0) or 0)
            labels = list(field_of(meta, "labels", []) or [])[:n]
            targets = set(field_of(meta, "target_labels", []) or [])
            boxes = arrays.get("boxes", np.zeros((0, 4)))[:n]
            rec.log(f"camera/rgb/{channel}", rr.Boxes2D(array=boxes, array_format=rr.Box2DFormat.XYXY, labels=labels,
                                                        colors=[TARGET if lab in targets else OTHER
                                                                for lab in labels]))
        elif kind == "map" and "obstacles" in arrays:
            occ = occupancy(arrays["obstacles"], arrays.get("explored", np.zeros_like(arrays["obstacles"])))
            image = np.select([occ == 100, occ == 0], [0, 230], 128).astype(np.uint8)
            self.map = {"origin_xz": tuple(field_of(meta, "origin_xz", (0.0, 0.0))),
                        "px_per_m": float(field_of(meta, "px_per_m", 1.0)), "size": occ.shape[0]}
            rec.log("map/occupancy", rr.Image(image))
        elif kind in ("frontiers", "path", "goal", "state"):
            if kind == "frontiers":
                pts = arrays.get("waypoints", np.zeros((0, 2)))[: int(field_of(meta, "n", 0) or 0)]
            elif kind == "path":
                pts = arrays.get("points", np.zeros((0, 2)))[: int(field_of(meta, "n", 0) or 0)]
            elif kind == "goal":
                pts = np.array([[field_of(meta, "x", 0.0), field_of(meta, "z", 0.0)]]) \
                    if field_of(meta, "kind") == "point" else np.zeros((0, 2))
            else:
                pts = np.asarray(arrays["pose"])[None, :2] if "pose" in arrays else np.zeros((0, 2))
            px = self._px(pts)
            if px is None:
                return
            if kind == "path":
                rec.log(f"map/occupancy/{channel}", rr.LineStrips2D([px], colors=[(255, 160, 0)]))
            else:
                color = {"frontiers": (30, 150, 255), "goal": (255, 0, 255), "state": (255, 255, 0)}[kind]
                rec.log(f"map/occupancy/{channel}", rr.Points2D(px, colors=[color], radii=3.0))

    def log_timing(self, stages: Mapping[str, Any]) -> None:
        for name, s in stages.items():
            if s.get("achieved_hz") is not None:
                self.rec.log(f"timing/{name}/achieved_hz", rr.Scalars(float(s["achieved_hz"])))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
