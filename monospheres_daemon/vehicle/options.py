"""Options of the vehicle link: which autopilot, where it is, how long to wait for it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from monospheres_daemon.options import option


@dataclass(frozen=True)
class VehicleOptions:
    """The autopilot backend and its MAVLink connection."""

    backend: Literal["px4", "ardupilot"] = option("px4", doc="px4 (MAVSDK) | ardupilot (pymavlink)")
    connection_url: str = option("udpin://127.0.0.1:14540", doc="MAVLink connection (MAVSDK URL syntax)")
    connect_timeout: float = option(10.0, lo=0.1, hi=600.0, unit="s", doc="wait this long for a heartbeat")
    ready_timeout: float = option(30.0, lo=0.1, hi=3600.0, unit="s", doc="wait this long for a valid local position")
    command_timeout: float = option(10.0, lo=0.1, hi=120.0, unit="s", doc="a command not answered in this time fails")
    takeoff_altitude: float = option(2.5, lo=0.5, hi=100.0, unit="m", doc="takeoff height above home")
    telemetry_rate: float = option(30.0, lo=1.0, hi=200.0, unit="Hz",
                                   doc="requested rate of position and attitude telemetry")
    forward_odometry: bool = option(False, doc="send the VIO odometry to the autopilot as external vision")
    odometry_max_rate: float = option(50.0, lo=1.0, hi=500.0, unit="Hz", doc="forwarded odometry is thinned to this")
