"""The exploration pilot: follows planned paths with the tracker and stops for live obstacles.

It joins the planner's decisions (paths to viewpoints, home paths) to the 50 Hz setpoint stream and
applies the two safety checks that run at the rate of VIO frames: the predicted trajectory for the
next ``safety_horizon`` seconds against the newest tracked points (a hit brakes to a standstill and
asks for a replan) and against the exploration bounding box (geofence). A new path is accepted only
if its first metres are clear of the live points and, after a stop, if it was planned after the stop.

Pure: time is passed in; the daemon and the lockstep loop drive the same pilot.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from monospheres_daemon.control.collision_check import CollisionVerdict, check_trajectory
from monospheres_daemon.control.geofence import GeofenceVerdict, check_geofence
from monospheres_daemon.control.options import ControlOptions
from monospheres_daemon.control.polyline import Polyline
from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.control.trajectory_tracker import TrajectoryTracker
from monospheres_daemon.geometry import Box, FloatArray

#: A momentum hit stops the vehicle if braking instead keeps it at least this much farther from the points (m).
STOP_GAIN = 0.1


class PilotState(enum.Enum):
    IDLE = "idle"  # no path: holding
    FOLLOWING = "following"  # tracking a path
    STOPPED = "stopped"  # collision or geofence stop: braking and waiting for a new path


@dataclass(frozen=True)
class SafetyVerdict:
    """The result of one safety check (at a VIO frame)."""

    collision: CollisionVerdict
    geofence: GeofenceVerdict | None
    stopped: bool

    @property
    def reason(self) -> str:
        if self.collision.hit:
            return (f"live point {self.collision.closest_distance:.2f} m from the trajectory "
                    f"in {self.collision.time_to_hit_s:.1f} s")
        if self.geofence is not None and self.geofence.breach:
            return f"trajectory leaves the exploration box in {self.geofence.time_to_breach_s:.1f} s"
        return ""


class ExplorationPilot:
    """Tracker plus safety stops, world ENU, time in seconds."""

    def __init__(self, options: ControlOptions, bounds: Box | None) -> None:
        self.options = options
        self.bounds = bounds
        self.tracker = TrajectoryTracker(options)
        self.state = PilotState.IDLE
        self.stopped_at = -np.inf
        self.stops = 0
        self.refused_paths = 0
        self._live_points = np.zeros((0, 3))
        self._fenced = True

    def reset(self, position: FloatArray, velocity: FloatArray | None, yaw: float) -> None:
        """Start from the vehicle's state with no path (hold)."""
        self.tracker.reset(position, velocity, yaw)
        self.state = PilotState.IDLE

    def follow(self, waypoints: FloatArray, goal_heading: float | None, planned_at: float,
               require_clear: bool = True, fenced: bool = True) -> bool:
        """Follow a new path planned at ``planned_at`` (s); returns whether it was accepted.

        A path planned before the last stop is refused, and so is one whose first metres pass a live
        point when ``require_clear`` (the caller should drop that goal and plan another). A path home
        has no alternative, so it is followed with ``require_clear=False`` and the live-cloud check
        stops it if it really runs into something; it is also not ``fenced``: its spheres may reach
        beyond the geofence's margin, and a geofence stop must not keep the vehicle from home.
        """
        stale = self.state == PilotState.STOPPED and planned_at <= self.stopped_at
        if stale or (require_clear and not self._path_clear(waypoints)):
            self.refused_paths += 1
            return False
        try:
            self.tracker.set_path(waypoints, goal_heading)
        except ValueError:
            self.refused_paths += 1
            return False
        self.state = PilotState.FOLLOWING
        self._fenced = fenced
        return True

    def hold(self) -> None:
        """Drop the path and brake to a hold."""
        self.tracker.clear()
        if self.state == PilotState.FOLLOWING:
            self.state = PilotState.IDLE

    def check(self, live_points: FloatArray, now: float) -> SafetyVerdict:
        """Check the predicted trajectory against the newest tracked points ``(N, 3)`` and the bounds."""
        pts = np.asarray(live_points, dtype=np.float64).reshape(-1, 3)
        self._live_points = pts
        o = self.options
        predicted = self.tracker.preview(o.safety_horizon, o.prediction_step)
        collision = check_trajectory(predicted, pts, o.safety_distance, o.prediction_step)
        if not collision.hit and self.state == PilotState.FOLLOWING:
            # The path ahead is clear; the reference's momentum may still carry it elsewhere first. That
            # stops the vehicle only where a stop helps: braking now must keep it clear, or farther away.
            coasting = self.tracker.motion_preview(o.safety_horizon, o.prediction_step)
            momentum = check_trajectory(coasting, pts, o.safety_distance, o.prediction_step)
            if momentum.hit:
                stopping = self.tracker.motion_preview(o.safety_horizon, o.prediction_step, braking=True)
                brake = check_trajectory(stopping, pts, o.safety_distance, o.prediction_step)
                if not brake.hit or brake.closest_distance > momentum.closest_distance + STOP_GAIN:
                    collision = momentum
        fence = None
        if self.bounds is not None and self._fenced:
            fence = check_geofence(predicted, self.bounds, o.geofence_margin, o.prediction_step)
        hit = collision.hit or (fence is not None and fence.breach)
        if hit and self.state == PilotState.FOLLOWING:
            self.state = PilotState.STOPPED
            self.stopped_at = now
            self.stops += 1
            self.tracker.clear()
        return SafetyVerdict(collision, fence, hit)

    def step(self, now: float) -> Setpoint:
        """The setpoint for ``now`` (braking when stopped or idle)."""
        return self.tracker.step(now)

    @property
    def reached(self) -> bool:
        return self.state == PilotState.FOLLOWING and self.tracker.reached

    def _path_clear(self, waypoints: FloatArray) -> bool:
        pts = self._live_points
        if len(pts) == 0:
            return True
        try:
            line = Polyline(waypoints)
        except ValueError:
            return False
        o = self.options
        start = line.project(self.tracker.setpoint.position)
        reach = min(line.length - start, o.max_speed * o.safety_horizon)
        samples = line.points_at(start + np.linspace(0.0, reach, max(int(reach / 0.25), 1) + 1))
        return not check_trajectory(samples, pts, o.safety_distance, o.prediction_step).hit
