"""`pip install .` gives a working `python -m pipeline`: every subpackage and the compiled atomics in
the wheel, and every runtime requirement declared."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
pytestmark = pytest.mark.slow


def test_the_installed_package_runs_without_the_source_tree(tmp_path: Path) -> None:
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    # no build isolation: this machine has setuptools already; the deps come from this venv
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", str(ROOT), "-w", str(tmp_path / "whl")],
                   check=True, timeout=300, cwd=tmp_path)
    (wheel,) = (tmp_path / "whl").glob("rtnav-*.whl")
    site = tmp_path / "site"
    subprocess.run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)], check=True, timeout=300)
    env = {**os.environ, "PYTHONPATH": str(site)}
    where = subprocess.run([sys.executable, "-c", "import shm._atomic, stages.detect.tfjs, pipeline; "
                            "print(pipeline.__file__, shm._atomic.__file__)"],
                           capture_output=True, text=True, env=env, cwd=tmp_path, timeout=60)
    assert where.returncode == 0, where.stderr
    assert all(p.startswith(str(site)) for p in where.stdout.split()), where.stdout
    out = subprocess.run([sys.executable, "-m", "pipeline", "check", str(ROOT / "profiles" / "perception.yaml")],
                         capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert out.returncode == 0 and "ok (4 stages" in out.stdout, out.stderr


def test_every_pinned_runtime_requirement_is_declared() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = {re.split(r"[=~<>!]", d)[0].strip().lower() for d in project["dependencies"]}
    extras = {re.split(r"[=~<>!]", d)[0].strip().lower() for ds in project["optional-dependencies"].values()
              for d in ds}
    pinned = {ln.split("==")[0].strip().lower() for ln in (ROOT / "requirements.txt").read_text().splitlines()
              if ln.strip() and not ln.startswith("#")}
    assert pinned - declared - extras == {"setuptools"}  # the build backend: pyproject's build-system has it
    assert declared | extras <= pinned  # and the lock pins every one of them
