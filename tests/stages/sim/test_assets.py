"""The furniture catalogue: categories, real sizes, licences, attribution."""

from __future__ import annotations

from stages.sim.assets.catalogue import cache_dir, categorise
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
