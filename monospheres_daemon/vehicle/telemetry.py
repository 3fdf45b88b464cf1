"""What the daemon knows about the vehicle: flight mode, landed state and the latest cached telemetry.

Positions, velocities and attitudes are in the world frame (ENU, metres, m/s, body FLU) whatever the
autopilot reports in; each backend converts from NED once, in :mod:`monospheres_daemon.vehicle.ned`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np

from monospheres_daemon.geometry import FloatArray


class FlightMode(Enum):
    """The autopilot's flight mode, common to PX4 and ArduPilot."""

    UNKNOWN = "unknown"
    READY = "ready"
    MANUAL = "manual"
    STABILIZED = "stabilized"
    ACRO = "acro"
    ALTCTL = "altctl"
    POSCTL = "posctl"
    HOLD = "hold"  # PX4 AUTO.LOITER, ArduPilot LOITER
    MISSION = "mission"
    TAKEOFF = "takeoff"
    LAND = "land"
    RTL = "rtl"
    OFFBOARD = "offboard"
    GUIDED = "guided"  # ArduPilot's external-control mode


class LandedState(Enum):
    """Whether the vehicle is on the ground, in the air or in between."""

    UNKNOWN = "unknown"
    ON_GROUND = "on_ground"
    TAKING_OFF = "taking_off"
    IN_AIR = "in_air"
    LANDING = "landing"


def _nan3() -> FloatArray:
    return np.full(3, np.nan)


@dataclass(frozen=True)
class VehicleTelemetry:
    """The latest telemetry, cached by a backend from the autopilot's streams.

    Attributes:
        stamp: local monotonic time of the latest update of any field (s).
        connected: the autopilot's heartbeat is being received.
        armed: motors armed.
        flight_mode: current flight mode.
        landed_state: on ground, taking off, in air, landing.
        position: ``(3,)`` local position, world ENU (m); NaN until the autopilot has a local position.
        velocity: ``(3,)`` local velocity, world ENU (m/s); NaN until known.
        attitude: ``(3, 3)`` ``R_world_body`` (body FLU); NaN until known.
        yaw: ENU heading of the body x axis (rad, CCW from world x); NaN until known.
        home_position: ``(3,)`` home, world ENU (m); NaN until the autopilot reports it.
        battery_remaining: state of charge, 0..1; NaN until known.
        battery_voltage: pack voltage (V); NaN until known.
        local_position_ok: the autopilot's estimator reports a valid local position.
        position_stamp: local monotonic time of the latest local position (s); NaN before the first.
    """

    stamp: float = float("nan")
    connected: bool = False
    armed: bool = False
    flight_mode: FlightMode = FlightMode.UNKNOWN
    landed_state: LandedState = LandedState.UNKNOWN
    position: FloatArray = field(default_factory=_nan3)
    velocity: FloatArray = field(default_factory=_nan3)
    attitude: FloatArray = field(default_factory=lambda: np.full((3, 3), np.nan))
    yaw: float = float("nan")
    home_position: FloatArray = field(default_factory=_nan3)
    battery_remaining: float = float("nan")
    battery_voltage: float = float("nan")
    local_position_ok: bool = False
    position_stamp: float = float("nan")

    def updated(self, stamp: float, **changes: object) -> VehicleTelemetry:
        """A copy with ``changes`` applied and ``stamp`` set (s, local monotonic)."""
        return replace(self, stamp=stamp, **changes)

    @property
    def in_air(self) -> bool:
        return self.landed_state in (LandedState.IN_AIR, LandedState.TAKING_OFF, LandedState.LANDING)
