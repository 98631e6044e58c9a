"""Install step: fetch sweethome3d-furniture through apt and build the catalogue.

    python -m stages.sim.assets.fetch [--from-deb FILE]

Never called at run time: the simulator only reads what this left in the cache folder.
`apt-get download` needs the package lists; on a fresh machine run `apt-get update` first (done here
when running as root). `dpkg -x` unpacks without installing, so no root is needed for that part.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from pipeline.errors import UserError
from stages.sim.assets.catalogue import (
    CATALOGUE_FILE,
    FURNITURE_DIR,
    PACKAGE,
    build_catalogue,
    cache_dir,
    write_attribution,
    write_catalogue,
)


def download_deb(dest: Path) -> Path:
    def download() -> subprocess.CompletedProcess[str]:
        return subprocess.run(["apt-get", "download", PACKAGE], cwd=dest, capture_output=True, text=True)

    if shutil.which("apt-get") is None:
        raise UserError(f"apt-get not found: install the Debian package {PACKAGE} by hand and pass --from-deb")
    got = download()
    if got.returncode != 0 and os.geteuid() == 0:
        subprocess.run(["apt-get", "update", "-q"], capture_output=True, text=True)
        got = download()
    if got.returncode != 0:
        raise UserError(f"apt-get download {PACKAGE} failed: {got.stderr.strip().splitlines()[-1:]} "
                        "(as a normal user, run `sudo apt-get update` first)")
    debs = sorted(dest.glob(f"{PACKAGE}_*.deb"))
    if not debs:
        raise UserError(f"apt-get download {PACKAGE} left no .deb in {dest}")
    return debs[-1]


def unpack(root: Path, deb: Path | None) -> None:
    """The package's files under `root/pkg` (downloading the .deb unless one is given)."""
    with tempfile.TemporaryDirectory(dir=root) as tmp:
        deb = deb or download_deb(Path(tmp))
        unpacked = Path(tmp) / "pkg"
        subprocess.run(["dpkg", "-x", str(deb), str(unpacked)], check=True)
        target = root / "pkg"
        if target.exists():
            shutil.rmtree(target)
        unpacked.replace(target)


def fetch(root: Path, deb: Path | None = None) -> Path:
    """Unpack the package into `root/pkg` and write the catalogue and ATTRIBUTION.md; idempotent. A
    catalogue of an older format is rebuilt from the package already unpacked (no download)."""
    if (root / CATALOGUE_FILE).exists():
        return root
    root.mkdir(parents=True, exist_ok=True)
    if deb is not None or not (root / "pkg" / FURNITURE_DIR).is_dir():
        unpack(root, deb)
    models = build_catalogue(root / "pkg")
    write_attribution(models, root / "ATTRIBUTION.md")
    write_catalogue(models, root / CATALOGUE_FILE)  # last: its presence means the cache is complete
    return root


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m stages.sim.assets.fetch", description=__doc__.split("\n")[0])
    ap.add_argument("--from-deb", type=Path, help="use this .deb instead of downloading it")
    args = ap.parse_args(argv)
    try:
        root = fetch(cache_dir(), args.from_deb)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from stages.sim.assets.catalogue import load_catalogue

    models = load_catalogue(root)
    by: dict[str, int] = {}
    for m in models:
        by[m.category] = by.get(m.category, 0) + 1
    print(f"{len(models)} models in {root}: " + ", ".join(f"{k} {v}" for k, v in sorted(by.items())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
