"""The obstacle map: synthetic depth of a wall lands on the right cells; simulator frames land on obstacles."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from stages.mapping.obstacle_map import MapConfig, ObstacleMap
from stages.mapping.projection import intrinsics
from stages.sim.kinematics import Pose
from stages.sim.render import CameraConfig, Renderer
from stages.sim.scenegen import generate_scene
from stages.sim.scenes import navgrid_of

W, H, HFOV, CAM_H = 160, 120, 79.0, 0.88


def wall_and_floor(wall_m: float | None, w: int = W, h: int = H) -> np.ndarray:
    """Depth (level camera) of a wall facing the camera `wall_m` ahead (None: no wall) above a floor."""
    f, _, cy = intrinsics(w, h, HFOV)
    v = (np.arange(h) + 0.5 - cy) / f  # > 0 below the image centre
    floor = np.where(v > 0, CAM_H / np.maximum(v, 1e-9), np.inf)  # depth where each row meets the floor
    depth = np.minimum(floor, np.inf if wall_m is None else wall_m)
    return np.broadcast_to(np.clip(depth, 0.5, 5.0)[:, None], (h, w)).astype(np.float32).copy()


def test_pixel_convention() -> None:
    m = ObstacleMap()
    assert m.world_to_px(0.0, 0.0) == (500, 500)
    assert m.world_to_px(1.0, 0.0) == (500, 520)  # columns grow with +x
    assert m.world_to_px(0.0, 1.0) == (520, 500)  # rows grow with +z
    assert m.world_to_px(-0.01, -0.01) == (499, 499)
    assert m.px_to_world(520, 500) == pytest.approx((0.025, 1.025))
    r, c = m.world_to_px(np.array([0.3, -2.2]), np.array([4.1, 0.0]))
    x, z = m.px_to_world(r, c)
    assert np.allclose(x, [0.325, -2.175]) and np.allclose(z, [4.125, 0.025])
    shifted = MapConfig(size_px=200, px_per_m=10.0, origin_xz=(5.0, -3.0))
    assert shifted.world_to_px(5.0, -3.0) == (100, 100)
    assert shifted.px_to_world(*shifted.world_to_px(7.3, 1.2)) == pytest.approx((7.35, 1.25))


def test_wall_ahead_marks_its_cells_and_hides_what_is_behind() -> None:
    m = ObstacleMap()
    m.update(wall_and_floor(2.0), (0.0, 0.0, 0.0, 0.0), HFOV, CAM_H, 0.5, 5.0)
    rows, cols = np.nonzero(m.obstacles)
    assert len(rows) > 0
    assert set(rows.tolist()) <= {459, 460}  # z = -2 (facing -z at yaw 0) is row 460
    half_width = 2.0 * math.tan(math.radians(HFOV / 2))  # the wall's visible half width (m)
    assert cols.min() == pytest.approx(500 - half_width * 20, abs=1.5)
    assert cols.max() == pytest.approx(500 + half_width * 20, abs=1.5)
    assert np.nonzero(m.explored)[0].min() > 460  # nothing at or beyond the wall
    assert m.explored[480, 500] and m.explored[470, 500]  # 1 m and 1.5 m ahead
    assert not m.explored[506, 500]  # behind the camera
    assert not m.explored[480, 470]  # outside the cone (1 m ahead, 1.5 m to the left)
    assert m.navigable[480, 500] and not m.navigable[458, 500] and not m.navigable[462, 500]
    assert m.navigable[455, 500]  # the dilation stays within the agent's radius (3.6 px)
    assert m.agent_px == (500, 500)
    assert m.explored_bbox is not None and m.explored_bbox[0] > 460


def test_turned_camera_sees_the_wall_on_its_axis() -> None:
    m = ObstacleMap()
    m.update(wall_and_floor(1.5), (1.0, 2.0, math.pi / 2, 0.0), HFOV, CAM_H, 0.5, 5.0)  # faces -x
    rows, cols = np.nonzero(m.obstacles)
    assert set(cols.tolist()) <= {489, 490}  # x = 1 - 1.5 = -0.5 is column 490
    assert abs(np.median(rows) - 540) <= 1  # centred on z = 2
    _, ec = np.nonzero(m.explored)
    assert ec.min() > 490


def test_no_return_is_free_space_but_not_an_obstacle() -> None:
    m = ObstacleMap()
    m.update(wall_and_floor(None), (0.0, 0.0, 0.0, 0.0), HFOV, CAM_H, 0.5, 5.0)
    assert not m.obstacles.any()
    assert m.explored[500 - 95, 500]  # out to the maximum range
    assert not m.explored[500 - 103, 500]


def test_too_near_surface_stops_the_rays() -> None:
    m = ObstacleMap()
    m.update(np.full((H, W), 0.5, np.float32), (0.0, 0.0, 0.0, 0.0), HFOV, CAM_H, 0.5, 5.0)
    assert not m.obstacles.any()
    rows, _ = np.nonzero(m.explored)
    assert rows.min() >= 500 - 0.5 * 20 - 2


def test_camera_pitched_at_the_floor_reveals_only_what_it_sees() -> None:
    pitch = -1.0  # 57 deg down: the top row meets the floor about 1.8 m ahead
    f, _, cy = intrinsics(W, H, HFOV)
    v = (np.arange(H) + 0.5 - cy) / f
    dy = -v * math.cos(pitch) + math.sin(pitch)  # height change per unit depth of each row's ray
    depth = np.broadcast_to(np.clip(CAM_H / -dy, 0.5, 5.0)[:, None], (H, W)).astype(np.float32)
    m = ObstacleMap()
    m.update(depth, (0.0, 0.0, 0.0, pitch), HFOV, CAM_H, 0.5, 5.0)
    assert not m.obstacles.any()
    rows, _ = np.nonzero(m.explored)
    assert m.explored[500 - 30, 500]  # 1.5 m ahead
    assert rows.min() >= 500 - 2.0 * 20


def test_obstacles_accumulate_and_explored_keeps_the_agents_region() -> None:
    m = ObstacleMap()
    m.update(wall_and_floor(None), (0.0, 0.0, 0.0, 0.0), HFOV, CAM_H, 0.5, 5.0)
    m.update(wall_and_floor(None), (10.0, 0.0, 0.0, 0.0), HFOV, CAM_H, 0.5, 5.0)  # out of reach of the first
    assert m.explored[480, 500 + 200] and not m.explored[480, 500]
    m.update(wall_and_floor(2.0), (10.0, 0.0, 0.0, 0.0), HFOV, CAM_H, 0.5, 5.0)
    m.update(wall_and_floor(None), (10.0, 0.0, math.pi, 0.0), HFOV, CAM_H, 0.5, 5.0)  # turn round
    assert m.obstacles[460, 700]  # the wall stays
    assert m.explored[480, 700] and m.explored[520, 700]


def _grid_cells(grid, m: ObstacleMap, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, z = m.px_to_world(rows, cols)
    return (np.floor((z - grid.origin[1]) / grid.resolution).astype(int),
            np.floor((x - grid.origin[0]) / grid.resolution).astype(int))


def test_simulator_frames_put_obstacles_on_the_scene_obstacles(catalogue) -> None:
    scene = generate_scene(11, catalogue)
    grid = navgrid_of(scene)
    cam = CameraConfig(W, H)
    renderer = Renderer(scene, cam, threads=1)
    rows, cols = np.nonzero(grid.free)
    m = ObstacleMap()
    for i, frac in enumerate((0.2, 0.45, 0.7)):
        j = int(len(rows) * frac)
        x, z = grid.centre(int(rows[j]), int(cols[j]))
        for yaw in (0.0, 2.1, 4.2):
            pose = Pose(x, z, yaw + i, 0.0)
            frame = renderer.render(pose, masks=False)
            m.update(frame.depth, (pose.x, pose.z, pose.yaw, pose.pitch), cam.hfov_deg, cam.camera_height,
                     cam.min_depth, cam.max_depth, floor_y=scene.floor_y)
    blocked = ~grid.free
    near_blocked = cv2.dilate(blocked.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)  # within 0.1 m
    floor_ish = cv2.dilate(grid.free.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)  # within 0.2 m

    def lookup(layer: np.ndarray, mask: np.ndarray) -> np.ndarray:
        gr, gc = _grid_cells(grid, m, *np.nonzero(mask))
        inside = (gr >= 0) & (gr < layer.shape[0]) & (gc >= 0) & (gc < layer.shape[1])
        out = np.ones(len(gr), bool)  # outside the grid counts as blocked, never as floor
        out[inside] = layer[gr[inside], gc[inside]]
        return out

    assert m.obstacles.sum() > 200
    assert lookup(near_blocked, m.obstacles).mean() >= 0.8
    assert m.explored.sum() > 2000
    gr, gc = _grid_cells(grid, m, *np.nonzero(m.explored))
    inside = (gr >= 0) & (gr < grid.free.shape[0]) & (gc >= 0) & (gc < grid.free.shape[1])
    assert inside.mean() > 0.95
    assert floor_ish[gr[inside], gc[inside]].mean() > 0.95
    assert m.navigable[m.explored].all()
