"""The lit renderer's bake and shading: subdivision, smooth normals, AO and lights, determinism."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from stages.sim.assets.models import box, quad, transformed
from stages.sim.kinematics import Pose
from stages.sim.lighting import LightingConfig, bake, baked, corner_normals, subdivide
from stages.sim.render import FLAT, LIT, CameraConfig, Renderer, ShadingConfig
from stages.sim.scene import Room, SceneBuilder, SceneObject
from stages.sim.tonemap import decode_lut, encode_lut


def room_scene():
    """A 4 x 4 m room (floor, ceiling, four walls) with a 0.6 m cube on the floor at (2.6, 2.0)."""
    b = SceneBuilder()
    b.rooms.append(Room(0, "living room", (0.0, 0.0, 4.0, 4.0)))
    b.add(quad(0, 0, 4, 4, 0.0, (150, 110, 75)))
    b.add(quad(0, 0, 4, 4, 2.5, (245, 245, 245)))
    for x, z, w, d in ((2, -0.05, 4.2, 0.1), (2, 4.05, 4.2, 0.1), (-0.05, 2, 0.1, 4.2), (4.05, 2, 0.1, 4.2)):
        b.add(transformed(box((w, 2.5, d), (230, 225, 220), bottom=False), x, z, 0.0))
    b.add(transformed(box((0.6, 0.6, 0.6), (200, 60, 60)), 2.6, 2.0, 0.0), 1)
    b.objects.append(SceneObject(1, "chair", "cube", "cube", 0, (2.6, 0.0, 2.0), 0.0, (0.6, 0.6, 0.6)))
    return b.build("test-room", 2.5)


def floor_value(lit, x: float, z: float, radius: float = 0.15) -> float:
    """Mean front-side irradiance (RGB summed) of the floor corners near (x, z)."""
    p = lit.vertices[lit.triangles]  # (M, 3, 3)
    near = (np.abs(p[..., 1]) < 1e-4) & (np.hypot(p[..., 0] - x, p[..., 2] - z) < radius)
    near &= (lit.tri_instance == 0)[:, None]
    assert near.any()
    return float(lit.irradiance[:, 0][near].sum(axis=-1).mean())


def test_subdivision_keeps_the_surface_and_its_orientation() -> None:
    v = np.array([[0, 0, 0], [2, 0, 0], [0, 0, 1], [5, 5, 5], [5.1, 5, 5], [5, 5.1, 5]], np.float32)
    t = np.array([[0, 2, 1], [3, 4, 5]], np.int32)
    nv, nt, parent, bary = subdivide(v, t, max_edge=0.5)
    area = np.linalg.norm(np.cross(nv[nt[:, 1]] - nv[nt[:, 0]], nv[nt[:, 2]] - nv[nt[:, 0]]), axis=1) / 2
    assert area[parent == 0].sum() == pytest.approx(1.0, rel=1e-5) and (parent == 1).sum() == 1
    assert (parent == 0).sum() == 25  # longest edge sqrt(5) / 0.5 -> 5 segments -> 25 pieces
    normal = np.cross(nv[nt[:, 1]] - nv[nt[:, 0]], nv[nt[:, 2]] - nv[nt[:, 0]])
    assert (normal[parent == 0, 1] > 0).all()  # as the parent's: (0,0,0),(0,0,1),(2,0,0) faces +y
    np.testing.assert_allclose(np.einsum("mkj,mjd->mkd", bary, v[t][parent]), nv[nt], atol=1e-5)


def test_corner_normals_round_a_sphere_and_keep_a_box_sharp() -> None:
    import trimesh

    s = trimesh.creation.icosphere(3)
    cn, *_ = corner_normals(np.asarray(s.vertices, np.float32), np.asarray(s.faces, np.int32))
    radial = s.vertices[s.faces] / np.linalg.norm(s.vertices[s.faces], axis=-1, keepdims=True)
    assert np.einsum("mkd,mkd->mk", cn, radial).min() > 0.999
    cube = box((1, 1, 1), (0, 0, 0))
    cn, face, *_ = corner_normals(cube.vertices, cube.triangles)
    np.testing.assert_allclose(cn, np.repeat(face[:, None], 3, axis=1), atol=1e-6)


@pytest.fixture(scope="module")
def room():
    scene = room_scene()
    return scene, bake(scene, LightingConfig(), threads=1)


def test_baked_ao_has_the_shape_and_range_and_darkens_contacts(room) -> None:
    scene, lit = room
    assert lit.irradiance.shape == (len(lit.triangles), 2, 3, 3) and lit.irradiance.dtype == np.float32
    assert np.isfinite(lit.irradiance).all() and (lit.irradiance >= 0).all()
    assert lit.ao.ndim == 1 and lit.ao.min() >= 0.0 and lit.ao.max() <= 1.0
    assert len(lit.triangles) > len(scene.triangles)  # the big floor, walls and ceiling were split
    p = lit.vertices
    # AO per welded position: open in the middle of the floor, occluded where the cube meets it
    from stages.sim.lighting import weld

    pos, _ = weld(lit.vertices)
    assert len(pos) == len(lit.ao)
    on_floor = np.abs(pos[:, 1]) < 1e-4
    open_floor = on_floor & (np.hypot(pos[:, 0] - 1.0, pos[:, 2] - 1.0) < 0.3)
    contact = on_floor & (np.abs(pos[:, 0] - 2.3) < 0.05) & (np.abs(pos[:, 2] - 2.0) < 0.2)
    assert lit.ao[open_floor].mean() > 0.9 and lit.ao[contact].mean() < lit.ao[open_floor].mean() - 0.2
    assert p.dtype == np.float32


def test_the_light_pool_falls_off_and_the_cube_casts_a_shadow(room) -> None:
    _, lit = room
    assert len(lit.lights) == 4  # 4 m room, 3.2 m spacing: 2 x 2
    light = lit.lights[np.argmin(np.hypot(lit.lights[:, 0] - 3.0, lit.lights[:, 2] - 3.0))]  # (3, 3)
    under = floor_value(lit, float(light[0]), float(light[2]))
    corner = floor_value(lit, 0.2, 3.8)
    assert under > 1.3 * corner
    # behind the cube as seen from the light at (3, 1): less light than the spot mirrored about x = 2
    # (the lights are symmetric about it, the cube is not)
    shadowed = floor_value(lit, 2.3, 2.6, 0.1)
    open_spot = floor_value(lit, 1.7, 2.6, 0.1)
    assert shadowed < open_spot


def test_lit_renders_are_deterministic_and_keep_the_masks(room) -> None:
    scene, _ = room
    cam = CameraConfig(64, 48)
    pose = Pose(1.0, 3.5, 0.0, -0.2)  # looking at -z: the cube ahead
    a = Renderer(scene, cam, threads=1, shading=LIT).render(pose)
    again = room_scene()  # rebuilt and re-baked from nothing
    b = Renderer(again, cam, threads=2, shading=LIT).render(pose)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.depth, b.depth)
    flat = Renderer(scene, cam, threads=1, shading=FLAT).render(pose)
    assert (a.instance == 1).sum() > 20
    assert np.mean(a.instance == flat.instance) > 0.99  # the same geometry, split into smaller pieces
    np.testing.assert_allclose(a.depth, flat.depth, atol=1e-3)
    other = Renderer(scene, cam, threads=1, shading=LIT).render(dataclasses.replace(pose, yaw=0.01))
    assert not np.array_equal(other.rgb, a.rgb)
    clean = Renderer(scene, cam, threads=1, shading=ShadingConfig("lit")).render(pose)  # no blur, no noise
    assert np.abs(clean.rgb.astype(int) - a.rgb.astype(int)).mean() < 12
    assert baked(scene) is baked(scene)


def test_lit_rays_follow_the_pose_and_a_miss_is_black_at_full_range(room) -> None:
    scene, _ = room
    cam = CameraConfig(32, 24)
    r = Renderer(scene, cam, threads=1, shading=ShadingConfig("lit"))  # no blur, no noise
    # the lit path's own rays (a reused buffer, the pitch cached) against the general ones; the
    # third pose returns to the first pitch
    for pose in (Pose(1.0, 3.5, 0.3, -0.2), Pose(2.0, 1.0, -2.0, 0.4), Pose(1.5, 3.0, 1.0, -0.2)):
        np.testing.assert_allclose(r._lit_rays(pose), r._rays(pose)[0], atol=1e-6)
    away = r.render(Pose(2.0, 20.0, math.pi, 0.0))  # outside the room, facing away from it
    assert (away.rgb == 0).all() and (away.depth == cam.max_depth).all()
    assert (away.instance == 0).all() and (away.category == scene.instance_category[0]).all()
    inside = r.render(Pose(1.0, 3.5, 0.0, -0.2))
    assert (inside.depth < cam.max_depth).all() and (inside.instance == 1).any()


def test_tone_curve_is_monotonic_and_inverts_gamma() -> None:
    lin = decode_lut()
    assert lin[0] == 0 and lin[255] == pytest.approx(1.0) and (np.diff(lin) > 0).all()
    table, scale = encode_lut()
    assert (np.diff(table.astype(int)) >= 0).all() and table[0] <= 1 and table[-1] == 255
    mid = table[int(0.18 * scale)]
    assert 100 < mid < 140  # 18% grey lands mid-scale after the curve and the sRGB encoding


def test_shading_mode_is_checked() -> None:
    with pytest.raises(ValueError, match="shading"):
        ShadingConfig("phong")
