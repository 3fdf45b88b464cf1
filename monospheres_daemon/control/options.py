"""Options of trajectory tracking, heading, safety checks and the mission."""

from __future__ import annotations

from dataclasses import dataclass

from monospheres_daemon.options import option


@dataclass(frozen=True)
class ControlOptions:
    """Flight limits and safety."""

    rate: float = option(50.0, lo=1.0, hi=1000.0, unit="Hz", doc="setpoint rate")
    max_speed: float = option(2.0, lo=0.1, hi=30.0, unit="m/s", doc="cruise speed along the path")
    max_vertical_speed: float = option(1.0, lo=0.1, hi=10.0, unit="m/s", doc="vertical speed limit")
    max_acceleration: float = option(2.0, lo=0.1, hi=20.0, unit="m/s^2", doc="acceleration limit")
    max_jerk: float = option(4.0, lo=0.1, hi=200.0, unit="m/s^3", doc="jerk limit")
    max_yaw_rate: float = option(0.8, lo=0.05, hi=10.0, unit="rad/s", doc="yaw rate limit")
    heading_change_per_metre: float = option(0.314, lo=0.01, hi=10.0, unit="rad/m",
                                             doc="at most this heading change per metre travelled")
    forward_facing: bool = option(True, doc="forward-facing flight (FFF): yaw along the direction of motion")
    safety_distance: float = option(1.0, lo=0.0, hi=20.0, unit="m",
                                    doc="predicted trajectory closer than this to a live point stops the vehicle")
    safety_horizon: float = option(3.0, lo=0.1, hi=30.0, unit="s", doc="how far ahead the trajectory is checked")
