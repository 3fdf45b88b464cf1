"""Pick the vehicle backend named in the options."""

from __future__ import annotations

from monospheres_daemon.vehicle.interface import Vehicle, VehicleError
from monospheres_daemon.vehicle.options import VehicleOptions


def create_vehicle(options: VehicleOptions) -> Vehicle:
    """The :class:`Vehicle` for ``options.backend`` (not yet connected: call ``connect()``).

    Raises:
        VehicleError: the backend is not available in this build.
    """
    if options.backend == "px4":
        from monospheres_daemon.vehicle.px4 import Px4Vehicle

        return Px4Vehicle(options)
    raise VehicleError(f"vehicle backend {options.backend!r} is not available yet (only px4)")
