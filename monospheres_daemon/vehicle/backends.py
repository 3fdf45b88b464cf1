"""Pick the vehicle backend named in the options."""

from __future__ import annotations

from monospheres_daemon.vehicle.interface import Vehicle, VehicleError
from monospheres_daemon.vehicle.options import VehicleOptions


def create_vehicle(options: VehicleOptions) -> Vehicle:
    """The :class:`Vehicle` for ``options.backend`` (not yet connected: call ``connect()``).

    Raises:
        VehicleError: the backend is unknown.
    """
    if options.backend == "px4":
        from monospheres_daemon.vehicle.px4 import Px4Vehicle

        return Px4Vehicle(options)
    if options.backend == "ardupilot":
        from monospheres_daemon.vehicle.ardupilot import ArduPilotVehicle

        return ArduPilotVehicle(options)
    raise VehicleError(f"unknown vehicle backend {options.backend!r} (px4 | ardupilot)")
