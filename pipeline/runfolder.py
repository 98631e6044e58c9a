"""Run folders: where a run writes its graph, logs, traces and profile; `runs/latest` points at the newest."""

from __future__ import annotations

import json
import os
import re
import time
from pathlib import Path
from typing import Any

from pipeline.errors import UserError

RUNS = Path("runs")
SOCKET_PATH_MAX = 107  # sun_path holds 108 bytes with the terminating NUL
LATEST = RUNS / "latest"


def new_run_dir(out: str | None) -> Path:
    """Create the run folder: `--out`, or a new one under runs/ that runs/latest then points at."""
    if out is not None:
        path = Path(out)
        if path.exists() and not path.is_dir():
            raise UserError(f"--out {out}: exists and is not a folder")
        if path.exists() and any(path.iterdir()):
            raise UserError(f"--out {out}: folder exists and is not empty")
    else:
        path = RUNS / time.strftime("%Y%m%d-%H%M%S")
        n = 1
        while path.exists():
            n += 1
            path = RUNS / f"{time.strftime('%Y%m%d-%H%M%S')}-{n}"
    if len(str((path / "control.sock").resolve()).encode()) > SOCKET_PATH_MAX:
        raise UserError(f"--out {path}: path too long for the control socket (at most {SOCKET_PATH_MAX - 13} "
                        "bytes)")
    try:
        (path / "logs").mkdir(parents=True, exist_ok=True)
        (path / "stages").mkdir(exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create run folder {path}: {exc.strerror}") from None
    if out is None:
        _point_latest(path)
    return path


def _point_latest(path: Path) -> None:
    tmp = RUNS / f".latest-{os.getpid()}"
    if tmp.is_symlink():
        tmp.unlink()
    tmp.symlink_to(path.resolve())
    tmp.replace(LATEST)


def run_id_for(path: Path) -> str:
    """The shm name part for a run: its folder's name, made safe, plus the supervisor's pid."""
    slug = re.sub(r"[^A-Za-z0-9_-]", "-", path.resolve().name)[:40] or "run"
    return f"{slug}-{os.getpid()}"


def resolve_run(arg: str | None) -> Path:
    path = Path(arg) if arg else LATEST
    if not (path / "run.json").exists():
        raise UserError(f"{path}: not a run folder (no run.json)")
    return path


def read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"{path}: missing") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from None


def write_json(path: Path, doc: Any) -> None:
    """Write whole or not at all: a reader never sees a half-written file."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=1, sort_keys=False) + "\n")
    tmp.replace(path)
