"""Where an eval ran: the machine (CPU model, cores, OS) and the commit (with `+dirty` when the
tracked files differ from it), recorded in `eval.json` and printed under the report's tables."""

from __future__ import annotations

import os
import platform
import subprocess

from pipeline.machine import cpu_line


def commit() -> str | None:
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD"], capture_output=True, timeout=10).returncode
        return head.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.TimeoutExpired):
        return None


def provenance() -> dict[str, str | int | None]:
    return {"machine": f"{os.cpu_count()} CPUs, {cpu_line()}, {platform.system()} {platform.release()}",
            "commit": commit()}
