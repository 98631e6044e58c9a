"""Generated apartments: determinism, room priors, connectivity, rendering and navigability."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from pipeline.errors import UserError
from stages.common.categories import CATEGORY_ID
from stages.sim.kinematics import Pose
from stages.sim.render import CameraConfig, Renderer
from stages.sim.scenegen import DOOR_CLEAR, DOOR_W, Wall, _split, generate_scene
from stages.sim.scenes import load_scene, navgrid_of


def digest(scene) -> str:
    return hashlib.sha256(scene.vertices.tobytes() + scene.triangles.tobytes()).hexdigest()


@pytest.fixture(scope="module")
def scene(catalogue):
    return generate_scene(11, catalogue)


def test_same_seed_same_scene(catalogue, scene) -> None:
    again = generate_scene(11, catalogue)
    assert digest(again) == digest(scene)
    assert [(o.category, o.position) for o in again.objects] == [(o.category, o.position) for o in scene.objects]
    assert digest(generate_scene(12, catalogue)) != digest(scene)


def test_rooms_follow_priors_and_all_connect(scene) -> None:
    kinds = {r.room_id: r.kind for r in scene.rooms}
    assert 3 <= len(scene.rooms) <= 8 and kinds[0] == "living room" and "bathroom" in kinds.values()
    for o in scene.objects:
        if o.category in ("bed", "toilet", "tv", "couch"):
            assert kinds[o.room_id] == {"bed": "bedroom", "toilet": "bathroom", "tv": "living room",
                                        "couch": "living room"}[o.category]
    grid = navgrid_of(scene)
    rows, cols = np.nonzero(grid.free)
    field = grid.distance_field([grid.centre(int(rows[len(rows) // 2]), int(cols[len(cols) // 2]))])
    for r in scene.rooms:  # every room has free floor reachable from every other
        x0, z0, x1, z1 = r.rect
        xs = grid.origin[0] + (cols + 0.5) * grid.resolution
        zs = grid.origin[1] + (rows + 0.5) * grid.resolution
        inside = (xs > x0) & (xs < x1) & (zs > z0) & (zs < z1)
        assert np.isfinite(field[rows[inside], cols[inside]]).mean() > 0.8, r.kind


def test_no_wall_ends_inside_a_doorway() -> None:
    """A later split's wall used to end wherever it fell, in one of every ten or so doorways it met
    (21 of 50 generated scenes had one): the halves left were narrower than the robot."""
    checked = 0
    for seed in range(100):
        walls = [Wall(True, 0.0, 0.0, 13.0, []), Wall(True, 10.0, 0.0, 13.0, []),
                 Wall(False, 0.0, 0.0, 10.0, []), Wall(False, 13.0, 0.0, 10.0, [])]
        _split(np.random.default_rng(seed), [(0.0, 0.0, 13.0, 10.0)], 8, walls)
        for wall in walls:
            for other in walls:
                ends_here = other.horizontal != wall.horizontal and wall.a <= other.at <= wall.b and any(
                    abs(e - wall.at) < 1e-9 for e in (other.a, other.b))
                for door in wall.doors if ends_here else []:
                    checked += 1
                    assert abs(other.at - door) >= DOOR_W / 2 + DOOR_CLEAR - 1e-9, (seed, wall, other)
    assert checked > 100


def test_render_depth_and_masks(scene) -> None:
    cam = CameraConfig(80, 60)
    r = Renderer(scene, cam, threads=1)
    room = scene.rooms[0]
    x0, z0, x1, _z1 = room.rect
    # Stand 1.5 m from the room's -z wall, looking straight at it (yaw 0 faces -z), camera level.
    grid = navgrid_of(scene)
    x = next(xx for xx in np.linspace(x0 + 0.5, x1 - 0.5, 20) if grid.navigable(xx, z0 + 1.5))
    frame = r.render(Pose(float(x), z0 + 1.5, 0.0, 0.0))
    assert frame.rgb.shape == (60, 80, 3) and frame.depth.shape == (60, 80)
    assert frame.depth.min() >= cam.min_depth and frame.depth.max() <= cam.max_depth
    centre = frame.depth[28:32, 38:42]
    assert np.median(centre) <= 1.5 + 1e-3  # the wall, or something standing in front of it
    seen = set(np.unique(frame.category)) - {0}
    ids = set(np.unique(frame.instance)) - {0}
    assert all(CATEGORY_ID[scene.objects[i - 1].category] in seen for i in ids)


def test_a_wall_seen_head_on_is_at_its_distance(catalogue) -> None:
    scene = generate_scene(11, catalogue)
    r = Renderer(scene, CameraConfig(40, 30, hfov_deg=30), threads=1)
    room = scene.rooms[0]
    x0, z0, x1, _z1 = room.rect
    grid = navgrid_of(scene)
    for x in np.linspace(x0 + 0.3, x1 - 0.3, 30):  # a column with nothing between camera and wall
        frame = r.render(Pose(float(x), z0 + 1.2, 0.0, 0.0))
        if (frame.instance[12:18, 17:23] == 0).all() and grid.navigable(float(x), z0 + 1.2):
            assert np.median(frame.depth[12:18, 17:23]) == pytest.approx(1.2, abs=0.01)
            return
    pytest.skip("no clear view of the wall in this scene")


def test_unknown_scene_is_a_one_line_error() -> None:
    with pytest.raises(UserError, match=r"unknown scene 'hm3d/x\.glb'"):
        load_scene("hm3d/x.glb")


def test_navigability_is_eroded_by_the_radius(scene) -> None:
    grid = navgrid_of(scene, robot_radius=0.18)
    wide = navgrid_of(scene, robot_radius=0.30)
    assert wide.free.sum() < grid.free.sum()
    assert not (wide.free & ~grid.free).any()
    assert math.isclose(grid.resolution, 0.05)


def test_pieces_against_walls_face_the_room_and_tvs_stand_on_cabinets(catalogue) -> None:
    """A couch, bed, toilet or TV has its back to a wall (the wall behind it, against its front +z
    turned by its yaw, is half its depth away) and so faces the room; a TV stands on a cabinet's top
    at the same place and yaw, or hangs at its wall elevation."""
    tvs = 0
    for seed in (11, 12, 13, 14):
        scene = generate_scene(seed, catalogue)
        rooms = {r.room_id: r for r in scene.rooms}
        for o in scene.objects:
            x, y, z = o.position
            if o.category in ("couch", "bed", "toilet", "tv"):
                x0, z0, x1, z1 = rooms[o.room_id].rect
                fx, fz = round(math.sin(o.yaw)), round(math.cos(o.yaw))
                behind = {(0, 1): z - z0, (0, -1): z1 - z, (1, 0): x - x0, (-1, 0): x1 - x}[(fx, fz)]
                depth = o.size[2]
                if o.category == "tv" and y < 0.95:  # on a stand: the stand's back is at the wall
                    depth = next(s.size[2] for s in scene.objects if s.category == "cabinet"
                                 and s.position[::2] == (x, z))
                assert abs(behind - (depth / 2 + 0.02)) < 1e-3, (seed, o.name)
            if o.category == "tv":
                tvs += 1
                model = next(m for m in catalogue if m.id == o.model_id)
                stands = [s for s in scene.objects if s.category == "cabinet" and s.position[::2] == (x, z)]
                if model.elevation_m:
                    assert y == model.elevation_m and not stands
                else:
                    assert len(stands) == 1 and stands[0].yaw == o.yaw, (seed, o.name)
                    stand = next(m for m in catalogue if m.id == stands[0].model_id)
                    assert y == (stand.top_m or stand.size_m[1]) and 0.4 <= y <= 0.9
    assert tvs >= 3
