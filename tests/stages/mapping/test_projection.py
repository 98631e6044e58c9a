"""Back-projection inverts the renderer: the points of a rendered depth image lie on the scene."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from stages.mapping.projection import back_project
from stages.sim.kinematics import Pose
from stages.sim.render import CameraConfig, Renderer
from stages.sim.scenegen import generate_scene
from stages.sim.scenes import navgrid_of


@pytest.mark.parametrize("pitch", [0.0, -0.4])
def test_rendered_depth_back_projects_onto_surfaces(catalogue, pitch: float) -> None:
    scene = generate_scene(11, catalogue)
    cam = CameraConfig(64, 48)
    grid = navgrid_of(scene)
    rows, cols = np.nonzero(grid.free)
    x, z = grid.centre(int(rows[len(rows) // 3]), int(cols[len(cols) // 3]))
    pose = Pose(x, z, 0.7, pitch)
    frame = Renderer(scene, cam, threads=1).render(pose)
    pts = back_project(frame.depth, cam.hfov_deg, (x, cam.camera_height, z), pose.yaw, pose.pitch,
                       min_depth=cam.min_depth, max_depth=cam.max_depth)
    assert len(pts) > 0.3 * frame.depth.size
    rc = o3d.t.geometry.RaycastingScene()
    mesh = o3d.t.geometry.TriangleMesh()
    mesh.vertex.positions = o3d.core.Tensor(scene.vertices)
    mesh.triangle.indices = o3d.core.Tensor(scene.triangles)
    rc.add_triangles(mesh)
    dist = rc.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()
    assert np.median(dist) < 1e-3 and np.percentile(dist, 99) < 0.01


def test_mask_selects_the_object() -> None:
    depth = np.full((4, 6), 2.0, np.float32)
    mask = np.zeros((4, 6), bool)
    mask[1, 2] = True
    pts = back_project(depth, 90.0, (0.0, 1.0, 0.0), 0.0, 0.0, mask=mask)
    assert pts.shape == (1, 3)
    assert pts[0, 2] == pytest.approx(-2.0)  # facing -z at yaw 0
    assert pts[0, 1] > 1.0  # a row above the centre is above the camera
