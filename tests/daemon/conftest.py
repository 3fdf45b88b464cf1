"""Fixtures of the daemon tests (the harness is in daemon_harness.py)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from daemon_harness import DaemonRun


@pytest.fixture
def daemon_run(tmp_path: Path) -> Iterator[Callable[..., DaemonRun]]:
    runs: list[DaemonRun] = []

    def start(overrides: dict | None = None) -> DaemonRun:
        run = DaemonRun(tmp_path, overrides)
        runs.append(run)
        return run

    yield start
    for run in runs:
        run.stop()
