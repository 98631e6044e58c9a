"""The furniture catalogue: every CC0 / CC-BY model of sweethome3d-furniture, by category.

Each library (`.sh3f`, a zip) carries `PluginFurnitureCatalog.properties`: entries `key#N=value`
with the model's name, Sweet Home 3D category, OBJ path, size in cm and creator; the library's
licence is in its header. Our categories are assigned from the model's name and tags.
"""

from __future__ import annotations

import json
import re
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

from pipeline.errors import UserError
from stages.cache import cache_root

PACKAGE = "sweethome3d-furniture"
FURNITURE_DIR = "usr/share/sweethome3d/furniture"
CATALOGUE_FILE = "catalogue-v2.json"  # v2: modelRotation, elevation, dropOnTopElevation

# Our category -> words that put a model in it (checked on the lower-cased name, then tags), in order.
CATEGORY_WORDS: list[tuple[str, tuple[str, ...]]] = [
    ("toilet", ("toilet", "wc")),
    ("couch", ("sofa", "couch", "settee")),
    ("bed", ("bed",)),
    ("tv", ("tv", "television")),
    ("plant", ("plant", "flower", "tree", "cactus", "ficus", "palm")),
    ("refrigerator", ("fridge", "refrigerator")),
    ("sink", ("sink", "washbasin")),
    ("chair", ("chair", "stool")),
    ("table", ("table", "desk")),
    ("cabinet", ("cabinet", "wardrobe", "dresser", "cupboard", "bookcase", "shelf", "chest")),
    ("bathtub", ("bath", "shower")),
    ("lamp", ("lamp",)),
]
# Accessories and parts named after what they belong to: a toilet brush is not a toilet.
EXCLUDE_WORDS = ("bedside", "door", "window", "railing", "stair", "brush", "paper", "dispenser", "remote",
                 "stand", "holder", "christmas")
LICENCES = {"public domain": "CC0", "creative commons attribution": "CC-BY"}


@dataclass(frozen=True)
class Model:
    id: str
    name: str
    category: str
    sh3d_category: str
    library: str  # the .sh3f file name
    obj: str  # member path of the OBJ inside the library
    size_m: tuple[float, float, float]  # width (x), height (y), depth (z)
    creator: str
    licence: str  # CC0 or CC-BY
    licence_text: str
    rotation: tuple[float, ...] | None = None  # modelRotation: 3x3 row-major, OBJ axes to y-up front +z
    elevation_m: float = 0.0  # where the bottom sits (wall TVs, upper cabinets, wall lamps)
    top_m: float | None = None  # dropOnTopElevation: where a piece put on it stands (None: its height)


def cache_dir() -> Path:
    """The unpacked furniture package and its catalogue, under the asset cache."""
    return cache_root() / PACKAGE


def categorise(name: str, tags: str = "") -> str | None:
    """Our category for a model name: the category word that comes last in the name (the head noun:
    a television cabinet is a cabinet), None for accessories and names with no category word."""
    text = name.lower()
    if any(re.search(rf"\b{w}", text) for w in EXCLUDE_WORDS):
        return None
    best: tuple[int, str] | None = None
    for cat, words in CATEGORY_WORDS:
        for w in words:
            for m in re.finditer(rf"\b{re.escape(w)}", text):
                if best is None or m.start() > best[0]:
                    best = (m.start(), cat)
    return best[1] if best else None


def licence_of(header: str) -> str | None:
    low = header.lower()
    return next((code for key, code in LICENCES.items() if key in low), None)


def parse_library(path: Path) -> list[Model]:
    with zipfile.ZipFile(path) as z:
        text = z.read("PluginFurnitureCatalog.properties").decode("latin-1")
    props: dict[str, dict[str, str]] = {}
    header: dict[str, str] = {}
    for line in text.splitlines():
        if not line or line.startswith("#") or "=" not in line:
            continue
        key, value = line.split("=", 1)
        if "#" in key:
            k, idx = key.split("#", 1)
            props.setdefault(idx, {})[k] = value.strip()
        else:
            header[key] = value.strip()
    lic_text = header.get("license", "")
    licence = licence_of(lic_text)
    if licence is None:
        return []  # neither CC0 nor CC-BY: not used
    out = []
    for idx, p in props.items():
        if "model" not in p or p.get("doorOrWindow") == "true":
            continue
        cat = categorise(p.get("name", ""), p.get("tags", ""))
        if cat is None:
            continue
        try:
            size = (float(p["width"]) / 100, float(p["height"]) / 100, float(p["depth"]) / 100)
            rotation = tuple(float(x) for x in p["modelRotation"].split()) if "modelRotation" in p else None
            elevation = float(p.get("elevation", 0)) / 100
            top = float(p["dropOnTopElevation"]) / 100 if float(p.get("dropOnTopElevation", -1)) > 0 else None
        except (KeyError, ValueError):
            continue
        if rotation is not None and len(rotation) != 9:
            continue
        out.append(Model(p.get("id", f"{path.stem}#{idx}"), p.get("name", ""), cat, p.get("category", ""),
                         path.name, p["model"].lstrip("/"), size, p.get("creator", "unknown"), licence, lic_text,
                         rotation, elevation, top))
    return sorted(out, key=lambda m: m.id)


def build_catalogue(package_root: Path) -> list[Model]:
    libs = sorted((package_root / FURNITURE_DIR).glob("*.sh3f"))
    if not libs:
        raise UserError(f"{package_root / FURNITURE_DIR}: no .sh3f furniture libraries")
    return [m for lib in libs for m in parse_library(lib)]


def write_catalogue(models: list[Model], path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps([asdict(m) for m in models], indent=1))
    tmp.replace(path)


def write_attribution(models: list[Model], path: Path) -> None:
    """Credits for every CC-BY model the simulator may place (CC0 ones are listed too, as courtesy)."""
    lines = ["# Furniture models and their authors", "",
             f"From the Debian package `{PACKAGE}` (Sweet Home 3D furniture libraries).", ""]
    for licence in ("CC-BY", "CC0"):
        chosen = [m for m in models if m.licence == licence]
        lines += [f"## {licence} ({len(chosen)} models)", ""]
        for m in chosen:
            lines.append(f"- {m.name} ({m.category}), by {m.creator}, {m.library}: {m.licence_text}")
        lines.append("")
    path.write_text("\n".join(lines))


def load_catalogue(root: Path | None = None) -> list[Model]:
    """The catalogue the install step built; a clear error if it has not run."""
    root = root or cache_dir()
    path = root / CATALOGUE_FILE
    if not path.exists():
        raise UserError(f"{path}: furniture catalogue missing; run `make assets` "
                        f"(python -m stages.sim.assets.fetch) to install {PACKAGE}")
    return [Model(**{**d, "size_m": tuple(d["size_m"]),
                     "rotation": tuple(d["rotation"]) if d["rotation"] is not None else None})
            for d in json.loads(path.read_text())]
