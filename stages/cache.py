"""Where the install step leaves fetched assets: $RTNAV_CACHE, else ~/.cache/rtnav (outside the
repo, so they are kept between clean clones on the same machine)."""

from __future__ import annotations

import os
from pathlib import Path


def cache_root() -> Path:
    env = os.environ.get("RTNAV_CACHE")
    return Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "rtnav"
