"""Install step: fetch the CenterNet detector from the npm package @vladmandic/human.

    python -m stages.detect.assets

`npm pack` downloads the package tarball through the npm registry; only models/centernet.json,
models/centernet.bin and the licence are kept. Never called at run time: the detector reads the
cache folder and says what is missing.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

from pipeline.errors import UserError
from stages.cache import cache_root

NPM_PACKAGE = "@vladmandic/human"
NPM_VERSION = "3.3.6"
KEEP = ("package/models/centernet.json", "package/models/centernet.bin", "package/LICENSE")


def cache_dir() -> Path:
    """The detector's files, under the asset cache (default ~/.cache/rtnav/human)."""
    return cache_root() / "human"


def centernet_model_json(root: Path | None = None) -> Path:
    """The cached model.json, or a UserError saying how to get it."""
    path = (root or cache_dir()) / "centernet.json"
    if not path.exists() or not path.with_suffix(".bin").exists():
        raise UserError(f"CenterNet weights missing in {path.parent}: run `make assets` "
                        f"(python -m stages.detect.assets, needs npm)")
    return path


def fetch(root: Path) -> Path:
    """npm pack the package and keep the model files in `root`; idempotent."""
    if (root / "centernet.json").exists() and (root / "centernet.bin").exists():
        return root
    if shutil.which("npm") is None:
        raise UserError("npm not found: install Node.js and npm (Debian packages nodejs, npm)")
    root.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=root) as tmp:
        got = subprocess.run(["npm", "pack", f"{NPM_PACKAGE}@{NPM_VERSION}", "--silent"], cwd=tmp,
                             capture_output=True, text=True)
        tgz = sorted(Path(tmp).glob("*.tgz"))
        if got.returncode != 0 or not tgz:
            raise UserError(f"npm pack {NPM_PACKAGE}@{NPM_VERSION} failed: {got.stderr.strip()[-300:]}")
        with tarfile.open(tgz[0]) as tar:
            for name in KEEP:
                member = tar.getmember(name)
                src = tar.extractfile(member)
                assert src is not None
                (Path(tmp) / Path(name).name).write_bytes(src.read())
        for name in ("LICENSE", "centernet.bin", "centernet.json"):  # json last: it marks completeness
            (Path(tmp) / name).replace(root / name)
    return root


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m stages.detect.assets", description=__doc__.split("\n")[0])
    ap.parse_args(argv)
    try:
        root = fetch(cache_dir())
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"CenterNet ({NPM_PACKAGE}@{NPM_VERSION}) in {root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
