"""Test-wide fixtures: unique run names and the no-leftovers checks on /dev/shm."""

from __future__ import annotations

import contextlib
import glob
import itertools
import os

import pytest

from shm import list_objects

TEST_PREFIX = f"rtnav.pytest{os.getpid()}"
_counter = itertools.count()


@pytest.fixture
def run_id() -> str:
    """A run name no other test or process uses; every object it creates starts with TEST_PREFIX."""
    return f"pytest{os.getpid()}-{next(_counter)}"


@pytest.fixture(autouse=True)
def no_leftovers_per_test(request: pytest.FixtureRequest):
    yield
    left = list_objects(TEST_PREFIX)
    if left:
        for name in left:  # clean up so one leak does not fail every later test
            os.unlink(os.path.join("/dev/shm", name))
        pytest.fail(f"{request.node.name} left shared-memory objects behind: {left}")


# rclpy's libraries load the LTTng tracer, which makes /dev/shm/lttng-ust-wait-* the first time a process
# imports them (here: collecting the ROS 2 tests); the suite removes those it brought into being
LTTNG_WAIT = "/dev/shm/lttng-ust-wait-*"
_lttng_before = set(glob.glob(LTTNG_WAIT))


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    for path in set(glob.glob(LTTNG_WAIT)) - _lttng_before:
        with contextlib.suppress(OSError):
            os.unlink(path)
    left = list_objects(TEST_PREFIX)
    if left:
        print(f"\nFAIL: the test suite left shared-memory objects behind: {left}")
        session.exitstatus = 1


SLOW_TIMEOUT_S = 600  # whole benchmarks and episodes wait on their own, longer bounds (up to 600 s)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """`slow` tests get pytest-timeout's bound raised to what their own waits allow: on a loaded VM
    the perception benchmark's quick run, 47 s quiet, passed 120 s once."""
    for item in items:
        if item.get_closest_marker("slow") and not item.get_closest_marker("timeout"):
            item.add_marker(pytest.mark.timeout(SLOW_TIMEOUT_S))
