"""The furniture catalogue: categories, real sizes, licences, attribution."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from stages.sim.assets import fetch as fetch_module
from stages.sim.assets.catalogue import CATALOGUE_FILE, FURNITURE_DIR, cache_dir, categorise, parse_library
from stages.sim.assets.models import load_model


def test_catalogue_covers_the_targets_with_free_licences(catalogue) -> None:
    cats = {m.category for m in catalogue}
    assert {"chair", "couch", "bed", "toilet", "tv", "plant", "table", "cabinet", "sink", "refrigerator"} <= cats
    assert {m.licence for m in catalogue} <= {"CC0", "CC-BY"}
    beds = [m for m in catalogue if m.category == "bed"]
    assert all(1.8 < max(m.size_m[0], m.size_m[2]) < 2.7 for m in beds if "baby" not in m.name.lower())  # metres
    attribution = (cache_dir() / "ATTRIBUTION.md").read_text()
    by = next(m for m in catalogue if m.licence == "CC-BY")
    assert by.creator in attribution and "## CC-BY" in attribution


def test_names_are_categorised_by_their_head_noun() -> None:
    assert categorise("Television cabinet") == "cabinet"
    assert categorise("Toilet brush") is None
    assert categorise("Sofa 3 seats") == "couch"
    assert categorise("Spider plant") == "plant"
    assert categorise("Bedside table") is None


def test_models_load_at_their_catalogue_size(catalogue) -> None:
    m = next(m for m in catalogue if m.category == "tv")
    mesh = load_model(m)
    lo, hi = mesh.bounds
    assert abs(lo[1]) < 1e-4
    for got, want in zip(hi - lo, m.size_m, strict=True):
        assert abs(got - want) < 1e-3
    assert len(mesh.triangles) == len(mesh.tri_material) == len(mesh.tri_uv)


def test_models_face_plus_z_after_their_catalogue_rotation(catalogue) -> None:
    """Backrests are at the back: the top fifth of a couch's vertices lies behind its centre (z < 0),
    also for the 2-seat sofa whose OBJ faces +x until the catalogue's rotation turns it (without it:
    +0.004 m, with it: -0.21 m)."""
    couches = [m for m in catalogue if m.category == "couch"]
    assert any(m.rotation is not None for m in couches), "the catalogue should carry a rotated couch"
    for m in couches:
        v = load_model(m).vertices
        top = v[v[:, 1] > np.quantile(v[:, 1], 0.8)]
        assert top[:, 2].mean() < 0, m.id
        ext = v.max(axis=0) - v.min(axis=0)
        assert np.allclose(ext, m.size_m, atol=1e-3), m.id


PROPS = "\n".join([
    "license=Creative Commons Attribution 3.0",
    "id#1=a", "name#1=Sofa", "model#1=/a/a.obj", "width#1=150", "height#1=80", "depth#1=90",
    "modelRotation#1=0 0 -1 0 1 0 1 0 0",
    "id#2=b", "name#2=Wall flat TV", "model#2=/b/b.obj", "width#2=100", "height#2=60", "depth#2=10",
    "elevation#2=100", "dropOnTopElevation#2=-1",
    "id#3=c", "name#3=Chest", "model#3=/c/c.obj", "width#3=140", "height#3=82", "depth#3=54",
    "dropOnTopElevation#3=75",
])


def write_library(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("PluginFurnitureCatalog.properties", PROPS)
    return path


def test_catalogue_reads_rotation_elevation_and_top(tmp_path) -> None:
    got = {m.id: m for m in parse_library(write_library(tmp_path / "lib.sh3f"))}
    assert got["a"].rotation == (0, 0, -1, 0, 1, 0, 1, 0, 0) and got["a"].elevation_m == 0
    assert got["b"].elevation_m == 1.0 and got["b"].top_m is None and got["b"].category == "tv"
    assert got["c"].top_m == 0.75 and got["c"].category == "cabinet"


def test_an_older_catalogue_is_rebuilt_from_the_unpacked_package_without_a_download(tmp_path, monkeypatch) -> None:
    write_library(tmp_path / "pkg" / FURNITURE_DIR / "lib.sh3f")
    (tmp_path / "catalogue.json").write_text("[]")  # the format before v2

    def no_download(dest: Path) -> Path:
        pytest.fail("fetch downloaded although the package was unpacked")

    monkeypatch.setattr(fetch_module, "download_deb", no_download)
    fetch_module.fetch(tmp_path)
    ids = {d["id"]: d for d in json.loads((tmp_path / CATALOGUE_FILE).read_text())}
    assert set(ids) == {"a", "b", "c"} and ids["a"]["rotation"] == [0, 0, -1, 0, 1, 0, 1, 0, 0]
