"""Running a test body where DDS cannot leave the machine: a new network namespace with only the
loopback interface up, and ROS discovery limited to this host. Tests run as root (as CI does)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).parents[3]
# UDP on loopback only: Fast DDS's shared-memory transport would leave its port files in /dev/shm
ISOLATED_ENV = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": "17",
                "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp", "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}


def isolated_command(argv: list[str]) -> list[str]:
    """`argv` run in a fresh network namespace after `ip link set lo up`, with a /dev/shm of its own (a
    private tmpfs, gone with the namespace: rclpy's LTTng tracer leaves its wait files in /dev/shm)."""
    return ["unshare", "--net", "--mount", "sh", "-c",
            'ip link set lo up && mount -t tmpfs -o size=1g tmpfs /dev/shm && exec "$0" "$@"', *argv]


def run_isolated(module: str, *args: str, timeout: float = 60) -> dict[str, Any]:
    """`python -m module args` in its own network namespace; its last stdout line, parsed as JSON."""
    env = {**os.environ, **ISOLATED_ENV, "PYTHONPATH": str(ROOT)}
    out = subprocess.run(isolated_command([sys.executable, "-m", module, *args]), capture_output=True, text=True,
                         env=env, cwd=ROOT, timeout=timeout)
    assert out.returncode == 0, f"{module} {args} exited {out.returncode}:\n{out.stdout[-3000:]}\n{out.stderr[-5000:]}"
    return json.loads(out.stdout.strip().splitlines()[-1])
