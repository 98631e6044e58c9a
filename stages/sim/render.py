"""CPU renderer on Open3D's RaycastingScene (Embree): RGB, depth, instance and category masks.

One ray per pixel through a pinhole camera (horizontal FoV, height, pitch). Colour is the hit
triangle's material (its texture sampled at the hit's UV, nearest texel) shaded by the angle
between the surface and the ray plus an ambient term. Depth is the distance along the optical
axis in metres, clipped to the sensor range like Habitat's depth sensor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from stages.sim.kinematics import Pose
from stages.sim.scene import Scene


@dataclass(frozen=True)
class CameraConfig:
    """Defaults follow HM3D-v1 (ANCHORS sec. 1); CPU graph files lower the resolution."""

    width: int = 640
    height: int = 480
    hfov_deg: float = 79.0
    camera_height: float = 0.88
    min_depth: float = 0.5
    max_depth: float = 5.0


@dataclass
class Frame:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres
    instance: np.ndarray | None = None  # (H, W) int32, 0 for structure or nothing
    category: np.ndarray | None = None  # (H, W) int32, scene.CATEGORY_ID


class Renderer:
    def __init__(self, scene: Scene, camera: CameraConfig, threads: int = 0):
        self.scene = scene
        self.camera = camera
        self.threads = threads
        self.rc = o3d.t.geometry.RaycastingScene(nthreads=threads) if threads else o3d.t.geometry.RaycastingScene()
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(scene.vertices, o3d.core.float32)
        mesh.triangle.indices = o3d.core.Tensor(scene.triangles, o3d.core.int32)
        self.rc.add_triangles(mesh)
        self._colors = np.stack([m.color for m in scene.materials]).astype(np.float32)
        self._textures = [m.texture for m in scene.materials]
        self._textured = np.array([t is not None for t in self._textures])
        w, h = camera.width, camera.height
        f = (w / 2) / math.tan(math.radians(camera.hfov_deg) / 2)
        u, v = np.meshgrid(np.arange(w) + 0.5 - w / 2, np.arange(h) + 0.5 - h / 2)
        # Camera frame: x right, y up, -z forward (OpenGL / Habitat convention).
        self._dirs_cam = np.stack([u / f, -v / f, -np.ones_like(u)], axis=-1).reshape(-1, 3).astype(np.float32)

    def _rays(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        cp, sp = math.cos(pose.pitch), math.sin(pose.pitch)
        cy, sy = math.cos(pose.yaw), math.sin(pose.yaw)
        pitch = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]], np.float32)
        yaw = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]], np.float32)
        rot = yaw @ pitch
        dirs = self._dirs_cam @ rot.T
        forward = rot @ np.array([0, 0, -1], np.float32)
        origin = np.array([pose.x, self.scene.floor_y + self.camera.camera_height, pose.z], np.float32)
        rays = np.concatenate([np.broadcast_to(origin, dirs.shape), dirs], axis=1)
        return rays, forward

    def render(self, pose: Pose, masks: bool = True) -> Frame:
        cam = self.camera
        rays, forward = self._rays(pose)
        hit = self.rc.cast_rays(o3d.core.Tensor(rays), nthreads=self.threads)
        t = hit["t_hit"].numpy()
        prim = hit["primitive_ids"].numpy()
        valid = np.isfinite(t)
        tri = np.where(valid, prim, 0).astype(np.int64)
        dirs = rays[:, 3:]
        depth = np.where(valid, t * (dirs @ forward), cam.max_depth)
        depth = np.clip(depth, cam.min_depth, cam.max_depth).astype(np.float32)
        mat = self.scene.tri_material[tri]
        color = self._colors[mat]
        if self._textured.any():
            self._sample_textures(color, mat, tri, hit["primitive_uvs"].numpy(), valid)
        normals = hit["primitive_normals"].numpy()
        lambert = np.abs(np.einsum("ij,ij->i", normals, dirs) / np.linalg.norm(dirs, axis=1))
        shade = 0.35 + 0.65 * lambert
        rgb = np.where(valid[:, None], color * shade[:, None], 0.0)
        frame = Frame(np.clip(rgb, 0, 255).astype(np.uint8).reshape(cam.height, cam.width, 3),
                      depth.reshape(cam.height, cam.width))
        if masks:
            inst = np.where(valid, self.scene.tri_instance[tri], 0).astype(np.int32)
            frame.instance = inst.reshape(cam.height, cam.width)
            frame.category = self.scene.instance_category[frame.instance]
        return frame

    def _sample_textures(self, color: np.ndarray, mat: np.ndarray, tri: np.ndarray, bary: np.ndarray,
                         valid: np.ndarray) -> None:
        textured = valid & self._textured[mat]
        if not textured.any():
            return
        idx = np.nonzero(textured)[0]
        uvs = self.scene.tri_uv[tri[idx]]  # (K, 3, 2)
        b1, b2 = bary[idx, 0:1], bary[idx, 1:2]
        uv = (1 - b1 - b2) * uvs[:, 0] + b1 * uvs[:, 1] + b2 * uvs[:, 2]
        for m in np.unique(mat[idx]):
            tex = self._textures[m]
            sel = mat[idx] == m
            th, tw = tex.shape[:2]
            px = (np.mod(uv[sel, 0], 1.0) * (tw - 1)).astype(np.int64)
            py = ((1 - np.mod(uv[sel, 1], 1.0)) * (th - 1)).astype(np.int64)
            color[idx[sel]] = tex[py, px]
