"""The vehicle interface the daemon flies through, whatever the autopilot (PX4, ArduPilot).

Every position, velocity and attitude that crosses this interface is in the world frame: ENU
(x east / forward at start, y north / left, z up), metres, m/s, radians, body FLU. Backends convert
to the autopilot's NED in one place (:mod:`monospheres_daemon.vehicle.ned`).

Commands return once the autopilot has accepted them (they do not wait for the manoeuvre to end:
watch :meth:`Vehicle.telemetry`, for example with :func:`wait_for`) and raise
:class:`VehicleCommandError` carrying the autopilot's result when it refuses or does not answer.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.vehicle.telemetry import VehicleTelemetry
from monospheres_daemon.vio import Odometry


class VehicleError(RuntimeError):
    """A failure of the vehicle link."""


class VehicleConnectionError(VehicleError):
    """No autopilot found at the connection URL, or the link was lost."""


class VehicleCommandError(VehicleError):
    """The autopilot refused a command or did not answer it.

    Attributes:
        command: the interface method that failed (``"arm"``, ``"start_offboard"``, ...).
        result: the autopilot's or the MAVLink library's result name (``"COMMAND_DENIED"``, ``"TIMEOUT"``, ...).
    """

    def __init__(self, command: str, result: str, detail: str = "") -> None:
        super().__init__(f"{command}: {result}" + (f" ({detail})" if detail else ""))
        self.command = command
        self.result = result


@runtime_checkable
class Vehicle(Protocol):
    """An autopilot seen from the companion computer (one asyncio loop)."""

    async def connect(self) -> None:
        """Open the link and wait for the autopilot's heartbeat (``connect_timeout``).

        Raises:
            VehicleConnectionError: no autopilot answered in time.
        """
        ...

    async def wait_ready(self, timeout: float) -> VehicleTelemetry:
        """Wait up to ``timeout`` seconds until the autopilot has a valid local position and reports it.

        Global position (GPS) is not required: VIO-only vehicles have none.

        Raises:
            VehicleError: not ready in time.
        """
        ...

    async def arm(self) -> None:
        """Arm the motors (on the ground)."""
        ...

    async def takeoff(self, altitude: float) -> None:
        """Take off to ``altitude`` metres above home, then hold there (autopilot takeoff mode)."""
        ...

    async def start_offboard(self, initial: Setpoint) -> None:
        """Send ``initial`` (world ENU) and switch to external control (PX4 OFFBOARD, ArduPilot GUIDED).

        The backend keeps re-sending the latest setpoint to the autopilot until :meth:`stop_offboard`.
        """
        ...

    async def send_setpoint(self, sp: Setpoint) -> None:
        """Stream a trajectory setpoint: world ENU position (m), velocity (m/s) and acceleration (m/s^2)
        feed-forward, ENU yaw (rad). Non-finite setpoints are counted, logged and dropped."""
        ...

    async def hold(self) -> None:
        """Stop and hold the current position (PX4 AUTO.LOITER, ArduPilot LOITER/BRAKE)."""
        ...

    async def land(self) -> None:
        """Land at the current horizontal position; the autopilot disarms after touchdown."""
        ...

    async def return_to_launch(self) -> None:
        """The autopilot's return-to-launch mode (climb, fly home, land)."""
        ...

    async def stop_offboard(self) -> None:
        """Leave external control; the autopilot holds position."""
        ...

    async def send_odometry(self, odom: Odometry) -> None:
        """Forward VIO odometry (world ENU, body FLU) to the autopilot's estimator as external vision.

        Thinned to ``odometry_max_rate``; non-finite poses are counted and dropped.
        """
        ...

    def telemetry(self) -> VehicleTelemetry:
        """The latest cached telemetry (never blocks)."""
        ...

    async def close(self) -> None:
        """Stop the background tasks and close the link (idempotent)."""
        ...


async def wait_for(
    vehicle: Vehicle,
    predicate: Callable[[VehicleTelemetry], bool],
    timeout: float,
    what: str,
    poll: float = 0.05,
) -> VehicleTelemetry:
    """Poll ``vehicle.telemetry()`` every ``poll`` seconds until ``predicate`` holds, for at most ``timeout`` s.

    Raises:
        VehicleError: ``what`` did not happen in time (the message names it and the last telemetry).
    """
    deadline = time.monotonic() + timeout
    while True:
        t = vehicle.telemetry()
        if predicate(t):
            return t
        if time.monotonic() >= deadline:
            raise VehicleError(
                f"timed out after {timeout:.1f} s waiting for {what} (mode {t.flight_mode.value}, "
                f"landed {t.landed_state.value}, armed {t.armed}, position {t.position.round(2).tolist()})"
            )
        await asyncio.sleep(poll)


async def wait_local_position(vehicle: Vehicle, timeout: float) -> VehicleTelemetry:
    """Wait until the autopilot is connected and reports a valid, finite local position (VIO: no GPS needed)."""
    return await wait_for(
        vehicle,
        lambda t: t.connected and t.local_position_ok and bool(np.isfinite(t.position).all()),
        timeout,
        "a valid local position",
    )
