"""Options of trajectory tracking, heading, safety checks and the mission."""

from __future__ import annotations

from dataclasses import dataclass

from monospheres_daemon.options import option


@dataclass(frozen=True)
class ControlOptions:
    """Flight limits, path following, heading and safety."""

    rate: float = option(50.0, lo=1.0, hi=1000.0, unit="Hz", doc="setpoint rate")
    max_speed: float = option(2.0, lo=0.1, hi=30.0, unit="m/s", doc="cruise speed along the path")
    max_vertical_speed: float = option(1.0, lo=0.1, hi=10.0, unit="m/s", doc="vertical speed limit")
    max_acceleration: float = option(2.0, lo=0.1, hi=20.0, unit="m/s^2", doc="acceleration limit")
    max_jerk: float = option(4.0, lo=0.1, hi=200.0, unit="m/s^3", doc="jerk limit")
    max_yaw_rate: float = option(0.8, lo=0.05, hi=10.0, unit="rad/s", doc="yaw rate limit")
    max_yaw_acceleration: float = option(1.6, lo=0.05, hi=50.0, unit="rad/s^2", doc="yaw acceleration limit")
    max_yaw_jerk: float = option(8.0, lo=0.05, hi=500.0, unit="rad/s^3", doc="yaw jerk limit")
    heading_change_per_metre: float = option(0.314, lo=0.01, hi=10.0, unit="rad/m",
                                             doc="at most this heading change per metre travelled")
    forward_facing: bool = option(True, doc="forward-facing flight (FFF): yaw along the direction of motion")
    min_alignment_distance: float = option(1.5, lo=0.0, hi=50.0, unit="m",
                                           doc="d_c: the last metres before a viewpoint flown purely translating")
    max_heading_offset: float = option(0.6, lo=0.0, hi=3.1416, unit="rad",
                                       doc="FFF: the camera axis stays this close to the direction of motion "
                                           "(half the camera's FoV less the safety tube's angle ahead)")
    heading_lookahead: float = option(1.0, lo=0.05, hi=20.0, unit="m",
                                      doc="forward direction = towards the path point this far ahead")
    yaw_preview_time: float = option(0.5, lo=0.0, hi=5.0, unit="s",
                                     doc="heading is taken this far ahead along the path to cover the yaw lag")
    turn_in_place_angle: float = option(1.2, lo=0.1, hi=3.1416, unit="rad",
                                        doc="FFF: with a larger heading error the vehicle stops and turns first")
    carrot_lookahead: float = option(1.5, lo=0.1, hi=20.0, unit="m", doc="carrot distance ahead along the path")
    profile_acceleration: float = option(1.0, lo=0.05, hi=20.0, unit="m/s^2",
                                         doc="deceleration and corner lateral acceleration of the speed profile")
    corner_cut_distance: float = option(0.4, lo=0.01, hi=10.0, unit="m",
                                        doc="corner speed as for an arc starting this far before the waypoint")
    max_step: float = option(0.1, lo=0.001, hi=1.0, unit="s",
                             doc="a late tick advances the reference by at most this")
    reaching_distance: float = option(1.0, lo=0.05, hi=10.0, unit="m", doc="goal reached within this distance")
    reached_speed: float = option(0.2, lo=0.01, hi=5.0, unit="m/s", doc="... and below this speed")
    safety_distance: float = option(1.5, lo=0.0, hi=20.0, unit="m",
                                    doc="predicted trajectory closer than this to a live point stops the vehicle")
    safety_horizon: float = option(3.0, lo=0.1, hi=30.0, unit="s", doc="how far ahead the trajectory is checked")
    prediction_step: float = option(0.1, lo=0.005, hi=1.0, unit="s", doc="time step of the predicted trajectory")
    geofence_margin: float = option(1.0, lo=0.0, hi=50.0, unit="m",
                                    doc="the trajectory must stay this far inside the exploration box")


@dataclass(frozen=True)
class MissionOptions:
    """Mission state machine: take-off, limits, failsafe timeouts and the energy-aware return home."""

    takeoff_altitude: float = option(1.5, lo=0.3, hi=100.0, unit="m", doc="take-off height above the start point")
    takeoff_tolerance: float = option(0.2, lo=0.01, hi=5.0, unit="m", doc="take-off done this close to the height")
    takeoff_timeout: float = option(30.0, lo=1.0, hi=600.0, unit="s", doc="land if take-off takes longer")
    preflight_timeout: float = option(30.0, lo=1.0, hi=600.0, unit="s", doc="give up preflight checks after this")
    arm_timeout: float = option(10.0, lo=1.0, hi=120.0, unit="s", doc="give up arming after this")
    mission_time_limit: float = option(1200.0, lo=1.0, hi=86400.0, unit="s",
                                       doc="return home this long after take-off")
    vio_max_age: float = option(0.5, lo=0.01, hi=10.0, unit="s", doc="a VIO frame older than this is stale")
    vio_timeout: float = option(1.0, lo=0.0, hi=60.0, unit="s", doc="hold after VIO is lost or stale this long")
    vio_land_timeout: float = option(10.0, lo=0.0, hi=600.0, unit="s", doc="land after VIO is lost this long")
    link_timeout: float = option(3.0, lo=0.1, hi=60.0, unit="s",
                                 doc="vehicle link lost this long in flight: stop commanding")
    mode_switch_grace: float = option(3.0, lo=0.1, hi=60.0, unit="s",
                                      doc="the autopilot may be out of the commanded mode this long")
    stopped_timeout: float = option(10.0, lo=0.1, hi=600.0, unit="s",
                                    doc="hold if no new path arrives this long after a collision stop")
    max_worker_restarts: int = option(3, lo=0, hi=1000, doc="more worker restarts than this: return home")
    battery_capacity_wh: float = option(60.0, lo=1.0, hi=10000.0, unit="Wh", doc="usable battery energy when full")
    cruise_power_w: float = option(250.0, lo=1.0, hi=100000.0, unit="W", doc="power draw in flight")
    return_speed: float = option(1.5, lo=0.1, hi=30.0, unit="m/s", doc="speed assumed for the flight home")
    descent_speed: float = option(0.7, lo=0.1, hi=10.0, unit="m/s", doc="speed assumed for the landing")
    home_detour_factor: float = option(1.5, lo=1.0, hi=10.0,
                                       doc="no home path known: straight-line distance home times this")
    battery_reserve: float = option(0.15, lo=0.0, hi=0.9,
                                    doc="return when the energy home plus this fraction of capacity is left")
    battery_land_floor: float = option(0.10, lo=0.0, hi=0.9, doc="land at once below this remaining fraction")
