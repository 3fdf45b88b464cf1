"""Suite-wide test policy.

The real-time flight tests (SITL vehicle, MAVSDK, daemon processes on loopback) depend on wall-clock
scheduling: on a loaded 2-core machine a take-off or the first exploration move can miss its window.
They are re-run up to twice on failure (pytest-rerunfailures); an assertion that fails three times
fails the suite. Pure tests are never re-run.
"""

from __future__ import annotations

import pytest

REAL_TIME_FLIGHT_TESTS = ("tests/sitl/", "tests/daemon/test_daemon_flight.py", "tests/daemon/test_daemon_process.py",
                          "tests/vehicle/test_vehicle_px4.py",
                          "tests/vehicle/test_vehicle_ardupilot.py", "tests/sim/test_sitl_")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        path = item.nodeid.replace("\\", "/")
        if any(path.startswith(prefix) for prefix in REAL_TIME_FLIGHT_TESTS):
            item.add_marker(pytest.mark.flaky(reruns=2, reruns_delay=2))
