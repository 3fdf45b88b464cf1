"""Simulated VIO from an autopilot's true pose: MAVLink truth samples in, VIO frames, odometry and status out.

The pure core of ``python -m vio_adapters.sim``. The shell feeds it the fields of the truth link's
LOCAL_POSITION_NED (position and velocity, local NED) and ATTITUDE_QUATERNION (``R_ned_frd`` as w x y z, body
FRD rates) with their ``time_boot_ms``; :meth:`SimVio.step` returns what to publish. Autopilot frames are
converted to the world frame (ENU, body FLU) in :func:`truth_sample` only.

The VIO clock is the autopilot's time since boot (``time_boot_ms`` / 1000 s): frame and odometry stamps are
the stamps of the truth samples they were made from, so they are exact and reproducible whatever the
adapter's scheduling. Liveness is judged on the adapter's own monotonic clock (``now``), passed in.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from monospheres_daemon.geometry import FloatArray, RigidTransform, ned_to_enu, rotation_frd_ned_to_flu_enu
from monospheres_daemon.sim.dynamics import MulticopterState
from monospheres_daemon.sim.sensor import SparseVioSensor
from monospheres_daemon.vio import Odometry, TrackingStatus, VioFrame
from monospheres_daemon.wire import VioStatus

#: A stamp this much before the previous one is an autopilot reboot (s); smaller steps back are dropped.
_REBOOT_STEP_BACK = 1.0
#: Stamps closer than this count as equal (s); ``time_boot_ms`` has millisecond resolution.
_STAMP_EPSILON = 5e-4


@dataclass(frozen=True)
class TruthSample:
    """The vehicle's true state at ``stamp`` (s, VIO clock): body FLU pose in world ENU, ENU velocity (m/s),
    world yaw rate (rad/s)."""

    stamp: float
    T_world_body: RigidTransform
    velocity: FloatArray
    yaw_rate: float


def truth_sample(
    time_boot_ms: int,
    position_ned: FloatArray,
    velocity_ned: FloatArray,
    q_ned_frd_wxyz: FloatArray,
    body_rates_frd: FloatArray,
) -> TruthSample | None:
    """A :class:`TruthSample` from autopilot NED / FRD values, or None if any is non-finite or not a rotation."""
    values = np.concatenate([position_ned, velocity_ned, q_ned_frd_wxyz, body_rates_frd]).astype(np.float64)
    q = values[6:10]
    norm = float(np.linalg.norm(q)) if np.isfinite(values).all() else math.nan
    if not (abs(norm - 1.0) < 1e-3):
        return None
    w, x, y, z = q / norm
    r_ned_frd = RigidTransform.from_quaternion(np.array([x, y, z, w]), np.zeros(3)).rotation
    r_enu_flu = rotation_frd_ned_to_flu_enu(r_ned_frd)
    rates_flu = values[10:13] * np.array([1.0, -1.0, -1.0])
    return TruthSample(
        stamp=time_boot_ms / 1000.0,
        T_world_body=RigidTransform(r_enu_flu, ned_to_enu(values[0:3])),
        velocity=ned_to_enu(values[3:6]),
        yaw_rate=float((r_enu_flu @ rates_flu)[2]),
    )


@dataclass
class _Attitude:
    stamp: float
    q_wxyz: FloatArray
    rates: FloatArray


@dataclass
class _Position:
    time_boot_ms: int
    position: FloatArray
    velocity: FloatArray


@dataclass
class SimVioOutput:
    """What one :meth:`SimVio.step` produced, in publishing order."""

    odometry: list[Odometry] = field(default_factory=list)
    frame: VioFrame | None = None
    status: VioStatus | None = None


class SimVio:
    """Pairs truth positions with attitudes and turns the samples into VIO output at the configured rates.

    A position is paired with the first attitude stamped at or after it (the project's SITL sends both with the
    same stamp), or, when the next position arrives first, with the latest attitude if it is at most
    ``max_pairing_skew`` s older (PX4 streams them at different rates). Point frames come at ``frame_rate`` on
    the VIO clock from the newest sample only (a busy adapter skips frames rather than falling behind);
    odometry at ``odometry_rate`` from every due sample. Status: INITIALISING until the first sample, OK while
    samples arrive, LOST once none arrived for ``lost_timeout`` s of ``now``; published on every change and
    every ``status_period`` s.
    """

    def __init__(
        self,
        sensor: SparseVioSensor,
        frame_rate: float,
        odometry_rate: float,
        lost_timeout: float = 1.0,
        status_period: float = 0.5,
        max_pairing_skew: float = 0.05,
    ) -> None:
        if not (frame_rate > 0 and odometry_rate > 0 and lost_timeout > 0 and status_period > 0):
            raise ValueError("rates, lost_timeout and status_period must be positive")
        self.sensor = sensor
        self.frame_period = 1.0 / frame_rate
        self.odometry_period = 1.0 / odometry_rate
        self.lost_timeout = lost_timeout
        self.status_period = status_period
        self.max_pairing_skew = max_pairing_skew
        self.dropped: Counter[str] = Counter()
        self.samples = 0
        self.frames = 0
        self._pending_position: _Position | None = None
        self._attitude: _Attitude | None = None
        self._new: list[TruthSample] = []
        self._last: TruthSample | None = None
        self._last_received_at = -math.inf
        self._next_frame = -math.inf
        self._next_odometry = -math.inf
        self._status: TrackingStatus | None = None
        self._status_sent_at = -math.inf

    # --- input ------------------------------------------------------------------------------------------------

    def on_local_position(self, time_boot_ms: int, position_ned: FloatArray, velocity_ned: FloatArray,
                          now: float) -> None:
        """A LOCAL_POSITION_NED (m, m/s) received at ``now``."""
        if self._pending_position is not None:
            self._pair_with_latest(now)
        self._pending_position = _Position(int(time_boot_ms), np.asarray(position_ned, dtype=np.float64),
                                           np.asarray(velocity_ned, dtype=np.float64))
        att = self._attitude
        if att is not None and 0.0 <= att.stamp - self._pending_position.time_boot_ms / 1000.0 + _STAMP_EPSILON \
                <= self.max_pairing_skew:
            self._pair(att, now)

    def on_attitude(self, time_boot_ms: int, q_ned_frd_wxyz: FloatArray, body_rates_frd: FloatArray,
                    now: float) -> None:
        """An ATTITUDE_QUATERNION (q1..q4 = w x y z of ``R_ned_frd``, body FRD rates in rad/s) received at ``now``."""
        self._attitude = _Attitude(time_boot_ms / 1000.0, np.asarray(q_ned_frd_wxyz, dtype=np.float64),
                                   np.asarray(body_rates_frd, dtype=np.float64))
        pending = self._pending_position
        if pending is not None and self._attitude.stamp >= pending.time_boot_ms / 1000.0 - _STAMP_EPSILON:
            self._pair(self._attitude, now)

    def _pair_with_latest(self, now: float) -> None:
        pending, att = self._pending_position, self._attitude
        assert pending is not None
        if att is not None and pending.time_boot_ms / 1000.0 - att.stamp <= self.max_pairing_skew:
            self._pair(att, now)
        else:
            self._pending_position = None
            self.dropped["unpaired_position"] += 1

    def _pair(self, att: _Attitude, now: float) -> None:
        pos = self._pending_position
        assert pos is not None
        self._pending_position = None
        stamp = pos.time_boot_ms / 1000.0
        last = self.latest
        rebooted = False
        if last is not None and stamp <= last.stamp + _STAMP_EPSILON:
            if stamp > last.stamp - _REBOOT_STEP_BACK:
                self.dropped["out_of_order"] += 1
                return
            rebooted = True
        if abs(att.stamp - stamp) > self.max_pairing_skew:
            self.dropped["unpaired_position"] += 1
            return
        sample = truth_sample(pos.time_boot_ms, pos.position, pos.velocity, att.q_wxyz, att.rates)
        if sample is None:
            self.dropped["invalid_truth"] += 1
            return
        if rebooted:
            self.dropped["autopilot_reboot"] += 1
            self._next_frame = self._next_odometry = -math.inf
        self._new.append(sample)
        self._last_received_at = now
        self.samples += 1

    # --- output -----------------------------------------------------------------------------------------------

    @property
    def latest(self) -> TruthSample | None:
        """The newest truth sample (before or after :meth:`step`)."""
        return self._new[-1] if self._new else self._last

    def status(self, now: float) -> TrackingStatus:
        if self.latest is None:
            return TrackingStatus.INITIALISING
        return TrackingStatus.OK if now - self._last_received_at <= self.lost_timeout else TrackingStatus.LOST

    def step(self, now: float) -> SimVioOutput:
        """Odometry for the due samples since the last step, a frame if one is due, and the status if it is time."""
        out = SimVioOutput()
        new, self._new = self._new, []
        for sample in new:
            if sample.stamp >= self._next_odometry - _STAMP_EPSILON:
                out.odometry.append(self.sensor.odometry(_state(sample)))
                self._next_odometry = _next_due(self._next_odometry, self.odometry_period, sample.stamp)
        if new:
            self._last = new[-1]
            if self._last.stamp >= self._next_frame - _STAMP_EPSILON:
                out.frame = self.sensor.observe(self._last.T_world_body @ self.sensor.T_body_cam, self._last.stamp)
                self._next_frame = _next_due(self._next_frame, self.frame_period, self._last.stamp)
                self.frames += 1
        status = self.status(now)
        if status != self._status or now - self._status_sent_at >= self.status_period:
            out.status = VioStatus(self._vio_time(now), status, _STATUS_TEXT[status])
            self._status, self._status_sent_at = status, now
        return out

    def _vio_time(self, now: float) -> float:
        """The VIO clock now: the last sample's stamp advanced by the local time since it arrived (0 before)."""
        if self._last is None:
            return 0.0
        return self._last.stamp + max(now - self._last_received_at, 0.0)


_STATUS_TEXT = {
    TrackingStatus.INITIALISING: "waiting for the vehicle's true pose",
    TrackingStatus.OK: "tracking",
    TrackingStatus.LOST: "truth pose stream stopped",
}


def _next_due(previous_due: float, period: float, stamp: float) -> float:
    """The next due stamp: one period after the last due one, or after ``stamp`` when that fell behind."""
    due = previous_due + period
    return due if due > stamp + _STAMP_EPSILON else stamp + period


def _state(sample: TruthSample) -> MulticopterState:
    r = sample.T_world_body.rotation
    return MulticopterState(
        stamp=sample.stamp,
        position=sample.T_world_body.translation,
        velocity=sample.velocity,
        acceleration=np.zeros(3),
        yaw=math.atan2(r[1, 0], r[0, 0]),
        yaw_rate=sample.yaw_rate,
        attitude=r,
        on_ground=False,
    )
