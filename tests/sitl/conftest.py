"""A SITL flight for the end-to-end tests: SITL vehicle + simulated VIO + daemon over loopback, stopped by PID."""

import time
from pathlib import Path

import pytest

from monospheres_daemon.sitl_stack import Operator, SitlStack, StackSpec, TelemetryMonitor


class SitlFlight:
    """One running stack with its operator link and telemetry monitor."""

    def __init__(self, out: Path, world: str = "small_room", mission_time_limit: float = 600.0,
                 overrides: dict | None = None, sitl_params: tuple[str, ...] = ()) -> None:
        spec = StackSpec(world=world, out_dir=out, mission_time_limit=mission_time_limit,
                         overrides=overrides or {}, sitl_params=sitl_params)
        self.stack = SitlStack(spec)
        self.operator: Operator | None = None
        self.monitor: TelemetryMonitor | None = None
        self.exploring_at: float | None = None

    def start(self) -> "SitlFlight":
        self.stack.start_vehicle_and_vio()
        self.operator = Operator(self.stack.ports.control, heartbeat_rate=10.0)
        self.stack.start_daemon()
        self.monitor = TelemetryMonitor(self.stack.zenoh_endpoints(), self.stack.spec.vehicle_id)
        return self

    def wait_state(self, *states: str, timeout: float) -> str:
        """Wait until the daemon reports one of ``states``; fails with the daemon's log tail otherwise."""
        ok = self.monitor.wait_for(lambda: self.monitor.mission_state() in states or not self.stack.alive("daemon"),
                                   timeout)
        state = self.monitor.mission_state()
        if not ok or state not in states:
            tail = self.stack.group.children["daemon"].log_tail(30)
            pytest.fail(f"mission state {state!r}, expected {states} within {timeout:.0f} s\n{tail}")
        return state

    def wait_exploring(self, timeout: float = 90.0) -> None:
        self.wait_state("exploring", timeout=timeout)
        if self.exploring_at is None:
            self.exploring_at = time.monotonic()

    def counter(self, name: str) -> int:
        state = self.monitor.state()
        return state.counters.get(name, 0) if state is not None else 0

    def states_since(self, t: float) -> list[str]:
        return [s.mission_state for at, s in list(self.monitor.states) if at >= t]

    def close(self) -> list[int]:
        """Stop everything; returns the PIDs still running afterwards (must be none)."""
        try:
            self.stack.stop()
        finally:
            if self.monitor is not None:
                self.monitor.close()
            if self.operator is not None:
                self.operator.close()
        time.sleep(0.2)
        return self.stack.group.running_pids()


@pytest.fixture
def sitl_flight(tmp_path):
    """A factory of flights, each stopped (and checked for leftovers) at teardown."""
    flights = []

    def make(**kw) -> SitlFlight:
        flight = SitlFlight(tmp_path / f"flight{len(flights)}", **kw)
        flights.append(flight)
        return flight.start()

    yield make
    leftovers = [pid for f in flights for pid in f.close()]
    assert leftovers == [], f"processes left running: {leftovers}"


@pytest.fixture(scope="module")
def shared_sitl_flight(tmp_path_factory):
    """One small_room flight shared by a module's tests (they run in file order)."""
    # Exploring small_room takes about 10 s; the daemon keeps looking for viewpoints (instead of going home when
    # none is left) so the battery, not the map, ends the mission.
    overrides = {"exploration": {"cycle": {"done_confirmations": 1000}}}
    flight = SitlFlight(tmp_path_factory.mktemp("shared"), world="small_room", mission_time_limit=600.0,
                        overrides=overrides).start()
    yield flight
    leftovers = flight.close()
    assert leftovers == [], f"processes left running: {leftovers}"
