"""Path following with ruckig: a carrot on the path, retargeted every control tick (world ENU).

Every tick the reference state (position, velocity, acceleration) is advanced along the time-optimal,
jerk-limited ruckig trajectory from the current reference to a carrot ``carrot_lookahead`` metres ahead
of the reference's projection on the path, reached with a target velocity along the path. The target
speed follows a profile that slows for sharp corners and comes to zero at the goal; within the lookahead
of the goal the carrot is the goal itself, reached at rest. Yaw is a separate 1-dof ruckig following
:func:`~monospheres_daemon.control.heading.desired_heading`.

Limits: the horizontal speed, acceleration and jerk norms are bounded by splitting ``max_speed``,
``max_acceleration`` and ``max_jerk`` between x and y along the current direction of travel (a box
inscribed in the circle); z has ``max_vertical_speed``. Only ruckig's local state-to-state generation is
used (never intermediate waypoints, which this ruckig version sends to a cloud service).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, RuckigError, Synchronization, Trajectory

from monospheres_daemon.control.heading import desired_heading
from monospheres_daemon.control.options import ControlOptions
from monospheres_daemon.control.polyline import Polyline
from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.geometry import FloatArray, wrap_angle

#: Smallest share of the horizontal limits given to the axis across the direction of travel.
_MIN_AXIS_SHARE = 0.25
#: The speed cap of the profile never goes below this, so the goal is reached in finite time (m/s).
_MIN_PROFILE_SPEED = 0.3
#: A smaller horizontal velocity change (m/s) splits acceleration along the travel direction instead.
_MIN_VELOCITY_CHANGE = 0.05
#: ... when braking: the stop follows the direction of motion, so the other axis needs almost nothing
#: (but see ``_brake_limits``: what it needs to undo the acceleration of a turn).
_BRAKE_AXIS_SHARE = 0.01
#: Target velocities are kept this fraction inside the per-axis limits (ruckig refuses targets beyond them).
_TARGET_SLACK = 0.999
_OK = (Result.Working, Result.Finished)


@dataclasses.dataclass(frozen=True)
class _State:
    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    yaw: float  # unwrapped (rad)
    yaw_rate: float
    yaw_acceleration: float
    path: Polyline | None = None
    goal_heading: float | None = None
    progress: float = 0.0


class TrajectoryTracker:
    """Streams jerk-limited setpoints along a path; time is passed in (``now``, seconds, any epoch)."""

    def __init__(self, options: ControlOptions) -> None:
        self.options = options
        self._otg3 = Ruckig(3)
        self._otg1 = Ruckig(1)
        self._in3 = InputParameter(3)
        self._in1 = InputParameter(1)
        self._traj3 = Trajectory(3)
        self._scratch3 = Trajectory(3)  # predict()'s rollouts, so _traj3 stays the one being flown
        self._traj1 = Trajectory(1)
        #: Where in ``_traj3`` the reference is (s); None when it holds no trajectory being flown.
        self._traj_age: float | None = None
        self._in1.max_velocity = [options.max_yaw_rate]
        self._in1.max_acceleration = [options.max_yaw_acceleration]
        self._in1.max_jerk = [options.max_yaw_jerk]
        self._state: _State | None = None
        self._last_now: float | None = None
        #: ruckig calculations that failed (the tick then brakes instead).
        self.errors = 0

    # ----------------------------------------------------------------------------------------- commands
    def reset(self, position: FloatArray, velocity: FloatArray | None = None, yaw: float = 0.0,
              acceleration: FloatArray | None = None) -> None:
        """Start from the vehicle's state (m, m/s, rad, m/s^2) with no path: the reference brakes to a hold.

        Raises:
            ValueError: a non-finite state.
        """
        p = np.asarray(position, dtype=np.float64).reshape(3)
        v = np.zeros(3) if velocity is None else np.asarray(velocity, dtype=np.float64).reshape(3)
        a = np.zeros(3) if acceleration is None else np.asarray(acceleration, dtype=np.float64).reshape(3)
        if not (np.isfinite(p).all() and np.isfinite(v).all() and np.isfinite(a).all() and math.isfinite(yaw)):
            raise ValueError(f"non-finite tracker state: position={p.tolist()} velocity={v.tolist()} "
                             f"acceleration={a.tolist()} yaw={yaw}")
        self._state = _State(p, v, a, float(yaw), 0.0, 0.0)
        self._last_now = None
        self._traj_age = None

    def set_path(self, waypoints: FloatArray, goal_heading: float | None = None) -> None:
        """Follow ``waypoints`` ``(K, 3)`` to the last one, arriving with ``goal_heading`` (rad) if given.

        Raises:
            ValueError: malformed waypoints (see :class:`Polyline`) or a non-finite goal heading;
                the previous path is kept.
        """
        state = self._require_state()
        path = Polyline(waypoints)
        if goal_heading is not None and not math.isfinite(goal_heading):
            raise ValueError(f"goal heading must be finite or None, got {goal_heading}")
        window = float(np.linalg.norm(path.points[0] - state.position)) + self.options.carrot_lookahead
        progress = path.project(state.position, 0.0, window)
        self._state = dataclasses.replace(state, path=path, goal_heading=goal_heading, progress=progress)

    def clear(self) -> None:
        """Drop the path: the reference brakes to standstill and holds there."""
        self._traj_age = None
        self._state = dataclasses.replace(self._require_state(), path=None, goal_heading=None, progress=0.0)

    def step(self, now: float) -> Setpoint:
        """Advance the reference to ``now`` (by at most ``max_step``) and return the setpoint."""
        state = self._require_state()
        dt = 1.0 / self.options.rate if self._last_now is None else now - self._last_now
        dt = float(np.clip(dt, 0.0, self.options.max_step)) if math.isfinite(dt) else 0.0
        if self._last_now is None or now > self._last_now:
            self._last_now = now
        if dt > 0.0:
            self._state = self._advance(state, dt, self._traj3)
            self._traj_age = dt if self._state is not state else None
        return self.setpoint

    def brake(self, now: float) -> Setpoint:
        """Collision stop: drop the path and brake to standstill along the current direction of motion."""
        self.clear()
        return self.step(now)

    def predict(self, horizon_s: float, dt: float) -> FloatArray:
        """Reference positions ``(T + 1, 3)`` at times ``0, dt, ..., T dt`` (T = ceil(horizon / dt)).

        Rolls the same carrot logic forward on a copy of the state; the tracker itself is not changed.
        """
        state = self._require_state()
        n = max(int(math.ceil(horizon_s / dt)), 0) if dt > 0.0 and math.isfinite(horizon_s) else 0
        out = np.empty((n + 1, 3))
        out[0] = state.position
        for k in range(1, n + 1):
            state = self._advance(state, dt, self._scratch3)
            out[k] = state.position
        return out

    def preview(self, horizon_s: float, dt: float) -> FloatArray:
        """A cheap prediction ``(T + 1, 3)`` at times ``0, dt, ..., T dt``: the path ahead of the reference.

        The reference moves along the path from its progress at its current speed (at least
        ``_MIN_PROFILE_SPEED``), plus its own braking distance; without a path it stays where it is.
        Costs microseconds where :meth:`predict` rolls ruckig forward (milliseconds), so the live-cloud
        check can run at every VIO frame.
        """
        state = self._require_state()
        n = max(int(math.ceil(horizon_s / dt)), 0) if dt > 0.0 and math.isfinite(horizon_s) else 0
        if state.path is None:
            return np.repeat(state.position[None], n + 1, axis=0)
        speed = max(float(np.linalg.norm(state.velocity)), _MIN_PROFILE_SPEED)
        out = state.path.points_at(state.progress + speed * dt * np.arange(n + 1))
        out[0] = state.position
        return out

    def motion_preview(self, horizon_s: float, dt: float, braking: bool = False) -> FloatArray:
        """Where the reference's own motion takes it ``(T + 1, 3)`` at times ``0, dt, ..., T dt``.

        Samples the jerk-limited trajectory of the last tick (towards the carrot, or braking) and holds its
        end (the carrot, on the path). Unlike :meth:`preview` it keeps the momentum: after the path
        turns, the reference still coasts on before it follows, and that is where it really goes in
        the next second. Without a trajectory (after reset or clear), the reference stays where it is.
        ``braking=True``: the trajectory a brake to standstill from now would fly instead.
        """
        state = self._require_state()
        n = max(int(math.ceil(horizon_s / dt)), 0) if dt > 0.0 and math.isfinite(horizon_s) else 0
        out = np.repeat(state.position[None], n + 1, axis=0)
        traj, age = self._traj3, self._traj_age
        if braking:
            traj, age = self._scratch3, 0.0
            if self._advance(dataclasses.replace(state, path=None), dt, traj) is state:
                return out
        if age is not None:
            end = traj.duration
            for k in range(1, n + 1):
                out[k] = traj.at_time(min(age + k * dt, end))[0]
        return out

    # -------------------------------------------------------------------------------------- properties
    @property
    def setpoint(self) -> Setpoint:
        """The current reference as a setpoint (yaw wrapped to [-pi, pi))."""
        s = self._require_state()
        return Setpoint(s.position, s.velocity, s.acceleration, float(wrap_angle(s.yaw)), s.yaw_rate)

    @property
    def has_path(self) -> bool:
        return self._state is not None and self._state.path is not None

    @property
    def progress(self) -> float:
        """Arc length (m) of the reference's projection on the path; 0 without a path."""
        return 0.0 if self._state is None else self._state.progress

    @property
    def remaining(self) -> float:
        """Path length (m) still ahead of the reference; 0 without a path."""
        s = self._state
        return 0.0 if s is None or s.path is None else max(s.path.length - s.progress, 0.0)

    @property
    def reached(self) -> bool:
        """The reference is within ``reaching_distance`` of the goal, at the end of the path, and slow."""
        s = self._state
        if s is None or s.path is None:
            return False
        o = self.options
        return bool(
            self.remaining <= o.reaching_distance
            and np.linalg.norm(s.position - s.path.goal) <= o.reaching_distance
            and np.linalg.norm(s.velocity) <= o.reached_speed
        )

    # -------------------------------------------------------------------------------------------- core
    def _require_state(self) -> _State:
        if self._state is None:
            raise RuntimeError("TrajectoryTracker.reset() must be called before use")
        return self._state

    def _advance(self, state: _State, dt: float, traj: Trajectory) -> _State:
        """The state ``dt`` (s) later, ``traj`` receiving the jerk-limited trajectory it is taken from."""
        o = self.options
        path = state.path
        yaw_target = state.yaw
        stop = True
        progress = state.progress
        carrot = state.position
        carrot_velocity = np.zeros(3)
        speed_cap = o.max_speed
        if path is not None:
            progress = max(progress, path.project(state.position, progress, progress + o.carrot_lookahead))
            speed = float(np.linalg.norm(state.velocity))
            heading = desired_heading(path, state.position, progress + speed * o.yaw_preview_time,
                                      state.goal_heading, state.yaw, o)
            yaw_target = state.yaw + float(wrap_angle(heading - state.yaw))
            stop = o.forward_facing and abs(yaw_target - state.yaw) > o.turn_in_place_angle
            s_c = min(progress + o.carrot_lookahead, path.length)
            carrot = path.point_at(s_c)
            speed_cap = max(self._profile_speed(path, progress), _MIN_PROFILE_SPEED)
            if s_c < path.length:
                carrot_velocity = self._profile_speed(path, s_c) * path.tangent_at(s_c)
        if stop:
            self._brake_limits(state)
        else:
            change = carrot_velocity - state.velocity
            push = change if np.hypot(change[0], change[1]) > _MIN_VELOCITY_CHANGE else carrot - state.position
            self._set_limits(carrot - state.position, push, _MIN_AXIS_SHARE, speed_cap)
        inp = self._in3
        inp.current_position = state.position
        inp.current_velocity = state.velocity
        inp.current_acceleration = state.acceleration
        inp.target_acceleration = [0.0, 0.0, 0.0]
        if stop:
            # Each axis brakes on its own: time-synchronised, an axis whose acceleration is above its small
            # share would stretch the whole stop (a 1.5 m stop from 2 m/s took 6 s and 4.5 m).
            inp.control_interface = ControlInterface.Velocity
            inp.synchronization = Synchronization.No
            inp.target_velocity = [0.0, 0.0, 0.0]
        else:
            inp.control_interface = ControlInterface.Position
            inp.synchronization = Synchronization.Time
            inp.target_position = carrot
            inp.target_velocity = carrot_velocity * self._target_scale(carrot_velocity)
        if not _calculate(self._otg3, inp, traj):
            self.errors += 1
            inp.control_interface = ControlInterface.Velocity
            inp.synchronization = Synchronization.No
            inp.target_velocity = [0.0, 0.0, 0.0]
            if not _calculate(self._otg3, inp, traj):
                # the split limits cannot hold the current state: brake with the full per-axis limits
                inp.max_velocity = [max(o.max_speed, abs(float(state.velocity[0]))),
                                    max(o.max_speed, abs(float(state.velocity[1]))),
                                    max(o.max_vertical_speed, abs(float(state.velocity[2])))]
                inp.max_acceleration = [max(o.max_acceleration, abs(float(x))) for x in state.acceleration]
                inp.max_jerk = [o.max_jerk] * 3
                if not _calculate(self._otg3, inp, traj):
                    return state
        p, v, a = traj.at_time(dt)
        y = self._in1
        y.current_position = [state.yaw]
        y.current_velocity = [state.yaw_rate]
        y.current_acceleration = [state.yaw_acceleration]
        y.target_position = [yaw_target]
        y.target_velocity = [0.0]
        y.target_acceleration = [0.0]
        yaw, yaw_rate, yaw_acc = state.yaw, 0.0, 0.0
        if _calculate(self._otg1, y, self._traj1):
            (yaw,), (yaw_rate,), (yaw_acc,) = self._traj1.at_time(dt)
        else:
            self.errors += 1
        return dataclasses.replace(
            state, position=np.asarray(p), velocity=np.asarray(v), acceleration=np.asarray(a),
            yaw=float(yaw), yaw_rate=float(yaw_rate), yaw_acceleration=float(yaw_acc), progress=progress,
        )

    def _profile_speed(self, path: Polyline, s: float) -> float:
        """Speed (m/s) allowed at arc length ``s``: cruise, braking for the goal and for sharp corners ahead.

        It caps the reference's speed at its own progress and sets the carrot's target speed.

        A corner of turning angle theta, cut ``corner_cut_distance`` (l) before its waypoint, is an arc of
        radius ``l / tan(theta / 2)``; its speed keeps the lateral acceleration at ``profile_acceleration``.
        """
        o = self.options
        a = o.profile_acceleration
        vertices = path.cumulative[1:]
        corner = np.full(len(vertices), np.inf)
        theta = path.turn_angles()
        with np.errstate(divide="ignore"):
            corner[:-1] = np.sqrt(a * o.corner_cut_distance / np.tan(0.5 * theta))
        corner[-1] = 0.0
        ahead = vertices >= s
        limits = np.sqrt(corner[ahead] ** 2 + 2.0 * a * (vertices[ahead] - s))
        return float(min(o.max_speed, limits.min(initial=np.inf)))

    def _set_limits(self, travel: FloatArray, push: FloatArray, min_share: float, speed: float) -> None:
        """Per-axis limits: speed split along ``travel``, acceleration and jerk along ``push`` (the needed
        velocity change), each share at least ``min_share`` and the x-y split of unit norm."""
        o = self.options
        v = _split(travel, min_share)
        a = _split(push, min_share)
        self._in3.max_velocity = [speed * v[0], speed * v[1], min(speed, o.max_vertical_speed)]
        self._in3.max_acceleration = [o.max_acceleration * a[0], o.max_acceleration * a[1], o.max_acceleration]
        self._in3.max_jerk = [o.max_jerk * a[0], o.max_jerk * a[1], o.max_jerk]

    def _brake_limits(self, state: _State) -> None:
        """Per-axis limits for a stop: split along the velocity, but each horizontal axis gets at least the
        share of the acceleration it has now, so a turn's acceleration is undone in ``a / j`` (0.5 s) rather
        than at the 1 % share, which let a stop in a turn drift 1.5 m sideways."""
        o = self.options
        self._set_limits(state.velocity, state.velocity, _BRAKE_AXIS_SHARE, o.max_speed)
        share = np.maximum(_split(state.velocity, _BRAKE_AXIS_SHARE),
                           np.minimum(np.abs(state.acceleration[:2]) / o.max_acceleration, 1.0))
        self._in3.max_acceleration = [o.max_acceleration * share[0], o.max_acceleration * share[1], o.max_acceleration]
        self._in3.max_jerk = [o.max_jerk * share[0], o.max_jerk * share[1], o.max_jerk]

    def _target_scale(self, velocity: FloatArray) -> float:
        """Largest factor <= 1 that keeps ``velocity`` within the per-axis velocity limits just set."""
        limits = np.asarray(self._in3.max_velocity) * _TARGET_SLACK
        mag = np.abs(velocity)
        with np.errstate(divide="ignore"):
            return float(min(1.0, np.min(np.where(mag > 0.0, limits / mag, np.inf))))


def _split(direction: FloatArray, min_share: float) -> FloatArray:
    """x and y shares ``(2,)`` of unit norm along ``direction``'s horizontal part, each >= ``min_share``."""
    h = np.abs(np.asarray(direction, dtype=np.float64)[:2])
    n = float(np.hypot(h[0], h[1]))
    u = h / n if n > 1e-9 else np.full(2, math.sqrt(0.5))
    w = np.maximum(u, min_share)
    return w / np.linalg.norm(w)


def _calculate(otg: Ruckig, inp: InputParameter, traj: Trajectory) -> bool:
    """Whether ruckig found a trajectory (it raises on some infeasible inputs, returns an error on others)."""
    try:
        return otg.calculate(inp, traj) in _OK
    except RuckigError:
        return False
