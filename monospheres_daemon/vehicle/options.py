"""Options of the vehicle link: which autopilot, where it is, how long to wait for it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from monospheres_daemon.options import option


@dataclass(frozen=True)
class ArduPilotOptions:
    """What only the ArduPilot backend uses."""

    set_ekf_origin: bool = option(False, doc="send SET_GPS_GLOBAL_ORIGIN at connect (needed without GPS)")
    ekf_origin: tuple[float, float, float] = option((47.397742, 8.545594, 488.0),
                                                    doc="EKF origin: latitude, longitude [deg], altitude AMSL [m]")
    hold_mode: Literal["brake", "loiter"] = option("brake", doc="the mode hold() and emergency_hold() switch to")
    setpoint_resend_rate: float = option(5.0, lo=4.0, hi=50.0, unit="Hz",
                                         doc="the latest setpoint is re-sent at this rate (GUIDED drops it after 3 s)")
    setpoint_stale: float = option(0.5, lo=0.05, hi=2.5, unit="s",
                                   doc="a re-sent setpoint older than this loses its velocity and acceleration")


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
    ardupilot: ArduPilotOptions = option(ArduPilotOptions(), doc="ArduPilot backend")
