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
    """Defaults follow HM3D-v1 (ANCHORS sec. 1); CPU graph files lower the resolution."""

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
    category: np.ndarray | None = None  # (H, W) int32, scene.CATEGORY_ID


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

    def _lit_setup(self) -> None:
        from stages.sim.tonemap import decode_lut, encode_lut

        decode = decode_lut()
        # every material as a texture (a plain colour as 1x1) in one flat atlas of linear RGB, so one
        # gather colours every hit
        textures = [_fit(t, TEXTURE_MAX) if t is not None else c.astype(np.uint8)[None, None]
                    for t, c in zip(self._textures, self._colors, strict=True)]
        h = np.array([t.shape[0] for t in textures], np.int32)
        w = np.array([t.shape[1] for t in textures], np.int32)
        self._tex_w, self._tex_w1, self._tex_h1 = w, (w - 1).astype(np.float32), (h - 1).astype(np.float32)
        self._tex_off = np.concatenate([[0], np.cumsum(h * w)[:-1]]).astype(np.int32)
        self._atlas = decode[np.concatenate([t.reshape(-1, 3) for t in textures])]
        self._encode, self._encode_scale = encode_lut()
        m = len(self.lit.triangles)
        self._irradiance = self.lit.irradiance.reshape(m * 2, 3, 3)  # float32: a cheap take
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

    def _render_lit(self, pose: Pose, masks: bool) -> Frame:
        cam, lit, sh = self.camera, self.lit, self.shading
        assert lit is not None
        rays, forward = self._rays(pose)
        hit = self.rc.cast_rays(o3d.core.Tensor(rays), nthreads=self.threads)
        t = hit["t_hit"].numpy()
        valid = np.isfinite(t)
        tri = np.where(valid, hit["primitive_ids"].numpy(), 0).astype(np.int64)
        dirs = rays[:, 3:]
        depth = np.where(valid, t * (dirs @ forward), cam.max_depth)
        depth = np.clip(depth, cam.min_depth, cam.max_depth).astype(np.float32)
        mat = lit.tri_material[tri]
        bary = hit["primitive_uvs"].numpy()
        weights = np.empty((len(tri), 3), np.float32)  # barycentric, for the UVs and the baked light
        weights[:, 1:] = bary
        weights[:, 0] = 1 - bary[:, 0] - bary[:, 1]
        uv = np.einsum("kc,kcd->kd", weights, lit.tri_uv[tri])
        uv -= np.floor(uv)
        px = (uv[:, 0] * self._tex_w1[mat]).astype(np.int32)
        py = ((1 - uv[:, 1]) * self._tex_h1[mat]).astype(np.int32)
        color = self._atlas[self._tex_off[mat] + py * self._tex_w[mat] + px]  # nearest texel, linear RGB
        back = np.einsum("ij,ij->i", hit["primitive_normals"].numpy(), dirs) > 0
        irr = np.take(self._irradiance, tri * 2 + back, axis=0)  # (K, 3 corners, RGB)
        linear = np.einsum("kc,kcd->kd", weights, irr) * color
        if not valid.all():
            linear[~valid] = 0
        idx = np.minimum((linear * (self._encode_scale * sh.exposure)).astype(np.int32), len(self._encode) - 1)
        rgb = self._encode[idx].reshape(cam.height, cam.width, 3)
        if sh.blur_sigma > 0:
            rgb = cv2.GaussianBlur(rgb, (0, 0), sh.blur_sigma)
        if sh.noise_std > 0:
            key = zlib.crc32(np.array([pose.x, pose.z, pose.yaw, pose.pitch], np.float64).tobytes())
            dy, dx = key % cam.height, (key // cam.height) % cam.width
            win = (slice(dy, dy + cam.height), slice(dx, dx + cam.width))
            rgb = cv2.subtract(cv2.add(rgb, self._noise_up[win]), self._noise_down[win])
        frame = Frame(rgb, depth.reshape(cam.height, cam.width))
        if masks:
            inst = np.where(valid, lit.tri_instance[tri], 0).astype(np.int32)
            frame.instance = inst.reshape(cam.height, cam.width)
            frame.category = self.scene.instance_category[frame.instance]
        return frame
