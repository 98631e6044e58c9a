"""HM3D-style scenes: a room the test builds and exports itself, loaded into the same renderer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from pipeline.errors import UserError
from stages.common.categories import CATEGORY_ID
from stages.sim.hm3d import read_semantic_txt
from stages.sim.kinematics import Pose
from stages.sim.render import CameraConfig, Renderer
from stages.sim.scenes import load_scene, navgrid_of

PARTS = [  # name, hm3d id, colour, extents (x, y, z), centre
    ("floor", 1, 0x102030, (4.0, 0.02, 4.0), (2.0, -0.01, 2.0)),
    ("wall", 2, 0x203040, (4.0, 2.5, 0.1), (2.0, 1.25, -0.05)),
    ("wall", 3, 0x304050, (4.0, 2.5, 0.1), (2.0, 1.25, 4.05)),
    ("chair", 4, 0xAA0000, (0.5, 0.9, 0.5), (2.0, 0.45, 0.6)),
    ("sofa", 5, 0x00AA00, (2.0, 0.8, 0.9), (2.0, 0.4, 3.4)),
]


def build_room(root: Path) -> str:
    scene_dir = root / "test" / "00000-room"
    scene_dir.mkdir(parents=True)
    meshes = []
    for _name, _oid, color, ext, centre in PARTS:
        m = trimesh.creation.box(extents=ext)
        m.apply_translation(centre)
        rgb = [(color >> 16) & 255, (color >> 8) & 255, color & 255, 255]
        m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=np.tile(rgb, (len(m.vertices), 1)))
        meshes.append(m)
    room = trimesh.util.concatenate(meshes)
    room.export(scene_dir / "room.basis.glb")
    room.export(scene_dir / "room.semantic.glb")
    lines = ["HM3D Semantic Annotations"] + [f'{oid},{color:06X},"{name}",0' for name, oid, color, _, _ in PARTS]
    (scene_dir / "room.semantic.txt").write_text("\n".join(lines) + "\n")
    return "test/00000-room/room.basis.glb"


def test_loaded_scene_renders_masks_and_navigates(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RTNAV_SCENES", str(tmp_path))
    scene = load_scene(build_room(tmp_path))
    assert sorted(o.category for o in scene.objects) == ["chair", "couch"]  # "sofa" maps to couch
    assert scene.floor_y == pytest.approx(-0.02, abs=1e-6)
    r = Renderer(scene, CameraConfig(64, 48, hfov_deg=60), threads=1)
    frame = r.render(Pose(2.0, 2.0, 0.0, -0.3))  # facing -z: the chair, then the wall
    assert CATEGORY_ID["chair"] in np.unique(frame.category)
    chair = frame.category == CATEGORY_ID["chair"]
    assert 1.0 < np.median(frame.depth[chair]) < 1.6  # its front face is 1.15 m away, seen from above
    grid = navgrid_of(scene)
    assert grid.navigable(2.0, 2.0) and not grid.navigable(2.0, 0.6) and not grid.navigable(2.0, 3.4)


def test_bad_semantic_file(tmp_path: Path) -> None:
    p = tmp_path / "x.semantic.txt"
    p.write_text("something else\n")
    with pytest.raises(UserError, match="not an HM3D semantic file"):
        read_semantic_txt(p)
    p.write_text('HM3D Semantic Annotations\n1,ZZZZZZ,"chair",0\n')
    with pytest.raises(UserError, match="line 2"):
        read_semantic_txt(p)
    with pytest.raises(UserError, match="no such file"):
        load_scene("nope/missing.basis.glb")
