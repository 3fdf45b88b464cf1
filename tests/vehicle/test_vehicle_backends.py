import dataclasses

import pytest

from monospheres_daemon.vehicle.ardupilot import ArduPilotVehicle
from monospheres_daemon.vehicle.backends import create_vehicle
from monospheres_daemon.vehicle.interface import Vehicle, VehicleError
from monospheres_daemon.vehicle.options import VehicleOptions
from monospheres_daemon.vehicle.px4 import Px4Vehicle
from monospheres_daemon.vehicle.telemetry import FlightMode, VehicleTelemetry


def test_px4_backend_is_a_vehicle():
    v = create_vehicle(VehicleOptions(backend="px4"))
    assert isinstance(v, Px4Vehicle) and isinstance(v, Vehicle)
    t = v.telemetry()
    assert isinstance(t, VehicleTelemetry) and not t.connected and t.flight_mode == FlightMode.UNKNOWN


def test_ardupilot_backend_is_a_vehicle():
    v = create_vehicle(VehicleOptions(backend="ardupilot"))
    assert isinstance(v, ArduPilotVehicle) and isinstance(v, Vehicle) and not v.telemetry().connected


def test_unknown_backend_is_refused_by_name():
    with pytest.raises(VehicleError, match="betaflight"):
        create_vehicle(dataclasses.replace(VehicleOptions(), backend="betaflight"))
