"""Options of the simulator: camera, sensor model, dynamics, battery."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from monospheres_daemon.geometry import CameraModel
from monospheres_daemon.options import option


@dataclass(frozen=True)
class CameraOptions:
    """The simulated camera (the paper's Bluefox with a fisheye lens)."""

    model: Literal["pinhole", "equidistant"] = option("equidistant", doc="pinhole | equidistant")
    width: int = option(752, lo=16, hi=10_000, unit="px", doc="image width")
    height: int = option(480, lo=16, hi=10_000, unit="px", doc="image height")
    fx: float = option(227.4, lo=1.0, hi=100_000.0, unit="px", doc="focal length x")
    fy: float = option(227.4, lo=1.0, hi=100_000.0, unit="px", doc="focal length y")
    cx: float = option(376.0, lo=0.0, hi=10_000.0, unit="px", doc="principal point x")
    cy: float = option(240.0, lo=0.0, hi=10_000.0, unit="px", doc="principal point y")
    distortion: tuple[float, float, float, float] = option((0.0, 0.0, 0.0, 0.0), doc="k1..k4 or k1 k2 p1 p2")


@dataclass(frozen=True)
class SensorOptions:
    """The sparse monocular VIO model: which landmarks are tracked and how well their depth is known."""

    max_range: float = option(30.0, lo=0.5, hi=500.0, unit="m", doc="landmarks farther than this are not tracked")
    min_range: float = option(0.3, lo=0.0, hi=10.0, unit="m", doc="landmarks closer than this are not tracked")
    max_tracked: int = option(250, lo=1, hi=100_000,
                              doc="tracked landmarks per frame (round-robin over the grid, longest-tracked first)")
    feature_grid: int = option(5, lo=1, hi=100, doc="image grid cells per side that share the tracked landmarks")
    image_margin: float = option(5.0, lo=0.0, hi=200.0, unit="px", doc="landmarks this close to the border are lost")
    min_parallax: float = option(0.05, lo=0.0, hi=1.5, unit="rad",
                                 doc="ray angle since first seen before a landmark gets a depth")
    pixel_noise: float = option(1.0, lo=0.0, hi=50.0, unit="px", doc="feature noise behind the inverse-depth error")
    lateral_noise: float = option(0.5, lo=0.0, hi=50.0, unit="px", doc="position noise across the viewing ray")
    max_depth_sigmas: float = option(3.0, lo=0.5, hi=10.0, doc="the stable noise samples are clipped to this")
    occlusion_tolerance: float = option(0.05, lo=0.0, hi=5.0, unit="m",
                                        doc="a ray hit this much short of a landmark occludes it")
    landmark_density_scale: float = option(1.0, lo=0.0, hi=100.0,
                                           doc="multiplies every face's texture density [features/m^2]")
    slam_points: int = option(0, lo=0, hi=100_000,
                              doc="with msckf_period: the longest-tracked landmarks with a depth reported every frame")
    msckf_period: float = option(0.0, lo=0.0, hi=60.0, unit="s",
                                 doc="other landmarks with a depth are reported once per period (0: every frame)")
    point_hold: float = option(0.0, lo=0.0, hi=60.0, unit="s",
                               doc="a reported landmark stays in the frames this long (as vio.openvins.point_hold)")
    odometry_rate: float = option(100.0, lo=1.0, hi=1000.0, unit="Hz", doc="odometry messages per second")
    tracking_loss_rate: float = option(0.0, lo=0.0, hi=10.0, unit="1/s",
                                       doc="expected tracking losses per second (0: never)")
    tracking_loss_duration: float = option(0.5, lo=0.0, hi=60.0, unit="s", doc="length of one tracking loss")
    drift_position: float = option(0.0, lo=0.0, hi=10.0, unit="m/sqrt(s)",
                                   doc="random-walk intensity of the position drift (0: none)")
    drift_yaw: float = option(0.0, lo=0.0, hi=1.0, unit="rad/sqrt(s)",
                              doc="random-walk intensity of the yaw drift (0: none)")
    camera_pitch: float = option(0.0, lo=-1.5, hi=1.5, unit="rad", doc="downward pitch of the forward camera")


@dataclass(frozen=True)
class DynamicsOptions:
    """Point-mass multicopter with a PX4-like cascaded position -> velocity controller."""

    xy_vel_max: float = option(12.0, lo=0.1, hi=50.0, unit="m/s", doc="horizontal speed limit (MPC_XY_VEL_MAX)")
    z_vel_max_up: float = option(3.0, lo=0.1, hi=20.0, unit="m/s", doc="climb speed limit (MPC_Z_VEL_MAX_UP)")
    z_vel_max_dn: float = option(1.5, lo=0.1, hi=20.0, unit="m/s", doc="descent speed limit (MPC_Z_VEL_MAX_DN)")
    tilt_max: float = option(0.785398, lo=0.05, hi=1.4, unit="rad", doc="tilt limit (MPC_TILTMAX_AIR)")
    acc_up_max: float = option(4.0, lo=0.1, hi=30.0, unit="m/s^2", doc="upward acceleration limit")
    acc_down_max: float = option(3.0, lo=0.1, hi=9.0, unit="m/s^2", doc="downward acceleration limit")
    yaw_rate_max: float = option(0.785398, lo=0.05, hi=10.0, unit="rad/s", doc="yaw rate limit (MPC_YAWRAUTO_MAX)")
    xy_p: float = option(0.95, lo=0.0, hi=10.0, unit="1/s", doc="horizontal position gain (MPC_XY_P)")
    z_p: float = option(1.0, lo=0.0, hi=10.0, unit="1/s", doc="vertical position gain (MPC_Z_P)")
    xy_vel_p: float = option(1.8, lo=0.0, hi=20.0, unit="1/s", doc="horizontal velocity P (MPC_XY_VEL_P_ACC)")
    xy_vel_i: float = option(0.4, lo=0.0, hi=20.0, unit="1/s^2", doc="horizontal velocity I (MPC_XY_VEL_I_ACC)")
    xy_vel_d: float = option(0.2, lo=0.0, hi=5.0, doc="horizontal velocity D (MPC_XY_VEL_D_ACC)")
    z_vel_p: float = option(4.0, lo=0.0, hi=20.0, unit="1/s", doc="vertical velocity P (MPC_Z_VEL_P_ACC)")
    z_vel_i: float = option(2.0, lo=0.0, hi=20.0, unit="1/s^2", doc="vertical velocity I (MPC_Z_VEL_I_ACC)")
    z_vel_d: float = option(0.0, lo=0.0, hi=5.0, doc="vertical velocity D (MPC_Z_VEL_D_ACC)")
    yaw_p: float = option(2.8, lo=0.0, hi=20.0, unit="1/s", doc="yaw gain (MC_YAW_P)")
    attitude_time_constant: float = option(0.1, lo=0.0, hi=2.0, unit="s",
                                           doc="lag of the achieved acceleration behind the command")
    disturbance_accel: float = option(0.05, lo=0.0, hi=5.0, unit="m/s^2",
                                      doc="std. of the seeded wind-like acceleration disturbance")
    disturbance_time_constant: float = option(2.0, lo=0.01, hi=100.0, unit="s",
                                              doc="correlation time of the disturbance")
    max_substep: float = option(0.01, lo=0.0001, hi=0.1, unit="s", doc="integration step limit")


@dataclass(frozen=True)
class BatteryOptions:
    """A LiPo pack whose drain grows with thrust."""

    capacity_wh: float = option(77.0, lo=0.1, hi=10_000.0, unit="Wh", doc="usable energy (4S 5.2 Ah)")
    cells: int = option(4, lo=1, hi=14, doc="cells in series")
    hover_power_w: float = option(260.0, lo=0.0, hi=20_000.0, unit="W", doc="electrical power at hover thrust")
    base_load_w: float = option(15.0, lo=0.0, hi=1_000.0, unit="W", doc="avionics and companion computer")
    internal_resistance: float = option(0.012, lo=0.0, hi=1.0, unit="ohm", doc="per-cell internal resistance")
    initial_remaining: float = option(1.0, lo=0.0, hi=1.0, doc="state of charge at start (fraction)")


@dataclass(frozen=True)
class LockstepOptions:
    """Rates of the one-process closed loop (``monospheres bench explore``), on the simulated clock."""

    mapping_rate: float = option(5.0, lo=0.0, hi=200.0, unit="Hz", doc="map updates per second (0: every frame)")
    planning_rate: float = option(4.0, lo=0.1, hi=100.0, unit="Hz", doc="planning iterations per second")
    metrics_period: float = option(1.0, lo=0.05, hi=600.0, unit="s", doc="explored area sampled this often")
    volume_period: float = option(10.0, lo=0.1, hi=3600.0, unit="s", doc="explored volume sampled this often")
    volume_resolution: float = option(1.0, lo=0.1, hi=10.0, unit="m", doc="grid step of the volume estimate")


@dataclass(frozen=True)
class SimOptions:
    """Simulator settings."""

    camera: CameraOptions = option(CameraOptions(), doc="simulated camera")
    frame_rate: float = option(20.0, lo=1.0, hi=200.0, unit="Hz", doc="VIO point frames per second")
    world: str = option("earthquake", doc="world name (config/worlds/<name>.yaml) or path to a world file")
    seed: int = option(0, lo=0, hi=2**31 - 1, doc="seed of landmarks, noise and disturbances")
    dynamics_rate: float = option(50.0, lo=1.0, hi=2000.0, unit="Hz", doc="vehicle dynamics steps per second")
    sensor: SensorOptions = option(SensorOptions(), doc="sparse monocular VIO model")
    dynamics: DynamicsOptions = option(DynamicsOptions(), doc="vehicle dynamics and position controller")
    battery: BatteryOptions = option(BatteryOptions(), doc="battery model")
    lockstep: LockstepOptions = option(LockstepOptions(), doc="closed-loop benchmark rates")


def camera_model(options: CameraOptions) -> CameraModel:
    """The :class:`CameraModel` described by ``options``."""
    return CameraModel(
        model=options.model,
        width=options.width,
        height=options.height,
        fx=options.fx,
        fy=options.fy,
        cx=options.cx,
        cy=options.cy,
        distortion=options.distortion,
    )
