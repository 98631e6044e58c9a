"""CPU renderer on Open3D's RaycastingScene (Embree): RGB, depth, instance and category masks.

One ray per pixel through a pinhole camera (horizontal FoV, height, pitch). Depth is the distance
along the optical axis in metres, clipped to the sensor range like Habitat's depth sensor. Colour
is the hit triangle's material (its texture sampled at the hit's UV, nearest texel), shaded by
`ShadingConfig.mode`:

- `flat` (the original baseline): the angle between the face and the ray plus an ambient term;
- `lit`: the irradiance baked once per scene (stages.sim.lighting: ceiling lights with soft
  shadows, coloured ambient with ambient occlusion, smooth per-corner normals) interpolated at the
  hit, times the albedo in linear light, tone-mapped and gamma-encoded through a lookup table; then
  the camera: a Gaussian blur (optics, and it smooths aliased edges) and sensor noise from a fixed
  seeded tile placed by a hash of the pose, so a pose always gives the same image.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from stages.sim.kinematics import Pose
from stages.sim.scene import Scene


@dataclass(frozen=True)
class CameraConfig:
    """Defaults follow HM3D-v1 as Habitat renders it; CPU graph files lower the resolution."""

    width: int = 640
    height: int = 480
    hfov_deg: float = 79.0
    camera_height: float = 0.88
    min_depth: float = 0.5
    max_depth: float = 5.0


@dataclass(frozen=True)
class ShadingConfig:
    """How RGB is made; `flat` is the original renderer, kept as the baseline."""

    mode: str = "flat"  # flat | lit
    exposure: float = 1.0  # lit: scales the baked irradiance before tone mapping
    blur_sigma: float = 0.0  # lit: Gaussian blur in pixels (0: none)
    noise_std: float = 0.0  # lit: sensor noise in 8-bit levels (0: none)

    def __post_init__(self) -> None:
        if self.mode not in ("flat", "lit"):
            raise ValueError(f"shading must be 'flat' or 'lit', not {self.mode!r}")


FLAT = ShadingConfig()
LIT = ShadingConfig("lit", exposure=1.0, blur_sigma=0.6, noise_std=2.0)  # the measured default of `lit`


TEXTURE_MAX = 128  # lit: textures are area-averaged down to this (a mip level: less aliasing, a cache-sized atlas)


def _fit(tex: np.ndarray, side: int) -> np.ndarray:
    h, w = tex.shape[:2]
    if max(h, w) <= side:
        return tex
    k = side / max(h, w)
    return cv2.resize(tex, (max(1, round(w * k)), max(1, round(h * k))), interpolation=cv2.INTER_AREA)


@dataclass
class Frame:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres
    instance: np.ndarray | None = None  # (H, W) int32, 0 for structure or nothing
    category: np.ndarray | None = None  # (H, W) int32, stages.common.categories.CATEGORY_ID


class Renderer:
    def __init__(self, scene: Scene, camera: CameraConfig, threads: int = 0,
                 shading: ShadingConfig = FLAT):
        self.scene = scene
        self.camera = camera
        self.threads = threads
        self.shading = shading
        self.rc = o3d.t.geometry.RaycastingScene(nthreads=threads) if threads else o3d.t.geometry.RaycastingScene()
        mesh = o3d.t.geometry.TriangleMesh()
        self.lit = None
        if shading.mode == "lit":
            from stages.sim.lighting import baked

            self.lit = baked(scene, threads)
        verts, tris = (self.lit.vertices, self.lit.triangles) if self.lit else (scene.vertices, scene.triangles)
        mesh.vertex.positions = o3d.core.Tensor(verts, o3d.core.float32)
        mesh.triangle.indices = o3d.core.Tensor(tris, o3d.core.int32)
        self.rc.add_triangles(mesh)
        materials = self.lit.materials if self.lit else scene.materials
        self._colors = np.stack([m.color for m in materials]).astype(np.float32)
        self._textures = [m.texture for m in materials]
        self._textured = np.array([t is not None for t in self._textures])
        if self.lit:
            self._lit_setup()
        w, h = camera.width, camera.height
        f = (w / 2) / math.tan(math.radians(camera.hfov_deg) / 2)
        u, v = np.meshgrid(np.arange(w) + 0.5 - w / 2, np.arange(h) + 0.5 - h / 2)
        # Camera frame: x right, y up, -z forward (OpenGL / Habitat convention).
        self._dirs_cam = np.stack([u / f, -v / f, -np.ones_like(u)], axis=-1).reshape(-1, 3).astype(np.float32)

    def _rotation(self, pose: Pose) -> np.ndarray:
        cp, sp = math.cos(pose.pitch), math.sin(pose.pitch)
        cy, sy = math.cos(pose.yaw), math.sin(pose.yaw)
        pitch = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]], np.float32)
        yaw = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]], np.float32)
        return yaw @ pitch

    def _origin(self, pose: Pose) -> tuple[float, float, float]:
        return (pose.x, self.scene.floor_y + self.camera.camera_height, pose.z)

    def _rays(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        rot = self._rotation(pose)
        dirs = self._dirs_cam @ rot.T
        forward = rot @ np.array([0, 0, -1], np.float32)
        origin = np.array(self._origin(pose), np.float32)
        rays = np.concatenate([np.broadcast_to(origin, dirs.shape), dirs], axis=1)
        return rays, forward

    def _lit_setup(self) -> None:
        from stages.sim.tonemap import decode_lut, encode_lut

        decode = decode_lut()
        # every material as a texture (a plain colour as 1x1) in one flat atlas of linear RGB, so one
        # gather colours every hit
        textures = [_fit(t, TEXTURE_MAX) if t is not None else c.astype(np.uint8)[None, None]
                    for t, c in zip(self._textures, self._colors, strict=True)]
        h = np.array([t.shape[0] for t in textures], np.int32)
        w = np.array([t.shape[1] for t in textures], np.int32)
        self._tex_w = w
        self._tex_size = np.stack([w - 1, h - 1], axis=1).astype(np.float32)  # (materials, 2): the last texel
        self._tex_off = np.concatenate([[0], np.cumsum(h * w)[:-1]]).astype(np.int32)
        self._atlas = decode[np.concatenate([t.reshape(-1, 3) for t in textures])]
        self._encode, self._encode_scale = encode_lut()
        # One row per triangle side: its three corners' (u, v, r, g, b), so a single take and one
        # einsum interpolate UVs and baked light together. Triangle m (one past the last) is the
        # sentinel a missed ray indexes: black, material 0, instance 0.
        m = len(self.lit.triangles)
        table = np.zeros((m + 1, 2, 3, 5), np.float32)
        table[:m, :, :, :2] = self.lit.tri_uv[:, None]
        table[:m, :, :, 2:] = self.lit.irradiance
        self._corners = table.reshape((m + 1) * 2, 15)
        self._sentinel = m
        self._tri_material = np.append(self.lit.tri_material, 0).astype(np.intp)
        self._tri_instance = np.append(self.lit.tri_instance, 0).astype(np.int32)
        self._tri_category = self.scene.instance_category[self._tri_instance].astype(np.int32)
        n = self.camera.width * self.camera.height
        self._ray_buffer = np.empty((n, 6), np.float32)
        self._ray_tmp = np.empty(n, np.float32)
        self._pitched: tuple[float, np.ndarray] | None = None  # (pitch, the camera's rays pitched)
        w, h = self.camera.width, self.camera.height
        rng = np.random.default_rng(zlib.crc32(f"noise-{w}x{h}".encode()))
        noise = np.round(rng.normal(0.0, 1.0, (2 * h, 2 * w, 3)) * self.shading.noise_std)
        self._noise_up = np.clip(noise, 0, 255).astype(np.uint8)  # added and subtracted with saturation
        self._noise_down = np.clip(-noise, 0, 255).astype(np.uint8)

    def render(self, pose: Pose, masks: bool = True) -> Frame:
        if self.lit is not None:
            return self._render_lit(pose, masks)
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

    def _lit_rays(self, pose: Pose) -> np.ndarray:
        """The rays of `pose` in the reused (N, 6) buffer, column by column and without BLAS: a BLAS
        call leaves its threads spinning, which takes the core a second ray-casting thread needs
        (measured: 2 threads no faster than 1 after a matmul)."""
        if self._pitched is None or self._pitched[0] != pose.pitch:
            cp, sp = math.cos(pose.pitch), math.sin(pose.pitch)
            dx, dy, dz = self._dirs_cam.T
            self._pitched = (pose.pitch, np.stack([dx, cp * dy - sp * dz, sp * dy + cp * dz]).astype(np.float32))
        px, py, pz = self._pitched[1]
        cy, sy = np.float32(math.cos(pose.yaw)), np.float32(math.sin(pose.yaw))
        rays, tmp = self._ray_buffer, self._ray_tmp
        for col, value in enumerate(self._origin(pose)):
            rays[:, col] = value
        np.multiply(px, cy, out=tmp)  # the yaw turns about the vertical: x and z mix, y stays
        tmp += sy * pz
        rays[:, 3] = tmp
        rays[:, 4] = py
        np.multiply(pz, cy, out=tmp)
        tmp -= sy * px
        rays[:, 5] = tmp
        return rays

    def _render_lit(self, pose: Pose, masks: bool) -> Frame:
        """Every per-pixel gather is an np.take (several times faster than fancy indexing for rows),
        into tables built once in _lit_setup; measured by `python -m bench.render`."""
        cam, sh = self.camera, self.shading
        rays = self._lit_rays(pose)
        hit = self.rc.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=self.threads)
        n = len(rays)
        # a miss has primitive id 2^32 - 1: the sentinel triangle
        tri = np.minimum(hit["primitive_ids"].numpy(), self._sentinel).astype(np.intp)
        # a ray's direction has a component of 1 along the optical axis, so t is the depth; a miss
        # is inf, clipped to the range like a real sensor's
        depth = np.clip(hit["t_hit"].numpy(), cam.min_depth, cam.max_depth)
        bary = hit["primitive_uvs"].numpy()
        weights = np.empty((n, 3), np.float32)  # barycentric, for the UVs and the baked light
        weights[:, 1:] = bary
        weights[:, 0] = 1 - bary[:, 0] - bary[:, 1]
        back = np.einsum("ij,ij->i", hit["primitive_normals"].numpy(), rays[:, 3:]) > 0
        corners = np.take(self._corners, tri * 2 + back, axis=0).reshape(n, 3, 5)
        interpolated = np.einsum("kc,kcd->kd", weights, corners)  # (n, 5): u, v, irradiance RGB
        mat = np.take(self._tri_material, tri)
        size = np.take(self._tex_size, mat, axis=0)
        uv = interpolated[:, :2] - np.floor(interpolated[:, :2])
        px = (uv[:, 0] * size[:, 0]).astype(np.int32)
        py = ((1 - uv[:, 1]) * size[:, 1]).astype(np.int32)
        texel = np.take(self._tex_off, mat) + py * np.take(self._tex_w, mat) + px
        linear = interpolated[:, 2:] * np.take(self._atlas, texel, axis=0)  # nearest texel, linear RGB
        idx = np.minimum((linear * (self._encode_scale * sh.exposure)).astype(np.int32), len(self._encode) - 1)
        rgb = np.take(self._encode, idx).reshape(cam.height, cam.width, 3)
        if sh.blur_sigma > 0:
            rgb = cv2.GaussianBlur(rgb, (0, 0), sh.blur_sigma)
        if sh.noise_std > 0:
            key = zlib.crc32(np.array([pose.x, pose.z, pose.yaw, pose.pitch], np.float64).tobytes())
            dy, dx = key % cam.height, (key // cam.height) % cam.width
            win = (slice(dy, dy + cam.height), slice(dx, dx + cam.width))
            rgb = cv2.subtract(cv2.add(rgb, self._noise_up[win]), self._noise_down[win])
        frame = Frame(rgb, depth.reshape(cam.height, cam.width))
        if masks:
            frame.instance = np.take(self._tri_instance, tri).reshape(cam.height, cam.width)
            frame.category = np.take(self._tri_category, tri).reshape(cam.height, cam.width)
        return frame
