"""Options of the VIO adapters (the ``vio:`` section of the settings)."""

from __future__ import annotations

from dataclasses import dataclass

from monospheres_daemon.options import option


@dataclass(frozen=True)
class OpenVinsOptions:
    """How the OpenVINS adapter reads OpenVINS topics (seen through zenoh-bridge-ros2dds or in a bag)."""

    calibration: str = option("", doc="path of kalibr_imucam_chain.yaml (required to start)")
    camera: str = option("cam0", doc="camera entry of the calibration file")
    key_prefix: str = option("", doc="zenoh-bridge-ros2dds namespace prepended to the topic keys")
    odometry_topic: str = option("ov_msckf/odomimu", doc="nav_msgs/Odometry of the IMU in the global frame")
    cloud_topics: tuple[str, ...] = option(
        ("ov_msckf/points_slam", "ov_msckf/points_msckf"), doc="sensor_msgs/PointCloud2 topics merged per stamp"
    )
    world_frame: str = option("global", doc="frame id of odometry and clouds (gravity aligned, z up)")
    imu_frame: str = option("imu", doc="child frame id of the odometry")
    body_imu_rpy: tuple[float, float, float] = option(
        (0.0, 0.0, 0.0), lo=-3.141593, hi=3.141593, unit="rad", doc="IMU orientation in the body FLU frame"
    )
    odometry_history: float = option(2.0, lo=0.1, hi=60.0, unit="s", doc="odometry kept for interpolation")
    odometry_wait: float = option(0.3, lo=0.0, hi=10.0, unit="s", doc="a cloud waits this long for odometry")
    max_odometry_gap: float = option(0.2, lo=0.0, hi=10.0, unit="s", doc="bracketing samples at most this far apart")
    stamp_tolerance: float = option(0.002, lo=0.0, hi=1.0, unit="s", doc="a sample this close counts as exact")
    merge_wait: float = option(0.05, lo=0.0, hi=5.0, unit="s", doc="wait for the other cloud topics of a stamp")
    lost_timeout: float = option(1.0, lo=0.05, hi=60.0, unit="s", doc="no odometry for this long: LOST")
    max_future: float = option(2.0, lo=0.0, hi=3600.0, unit="s", doc="stamps further ahead of the stream are dropped")
    max_points: int = option(20000, lo=1, hi=50000, doc="clouds with more points are dropped")
    association_radius: float = option(0.05, lo=0.0, hi=5.0, unit="m", doc="point kept its id within this radius")
    origin_epsilon: float = option(1e-6, lo=0.0, hi=1.0, unit="m", doc="points this close to the origin are dropped")
    id_field: str = option("id", doc="PointCloud2 field holding landmark ids, used when present")
    variance_field: str = option("covariance", doc="PointCloud2 field: position variance, used when present [m^2]")
    point_hold: float = option(0.5, lo=0.0, hi=60.0, unit="s",
                               doc="a point stays in the frames this long after its cloud (MSCKF points come once)")


@dataclass(frozen=True)
class SupervisorOptions:
    """Child processes the adapter starts and restarts (empty command: not started)."""

    openvins_command: tuple[str, ...] = option((), doc="argv that starts OpenVINS, e.g. ros2 launch ...")
    bridge_command: tuple[str, ...] = option((), doc="argv that starts zenoh-bridge-ros2dds")
    restart_delay: float = option(1.0, lo=0.01, hi=600.0, unit="s", doc="first restart back-off")
    max_restart_delay: float = option(30.0, lo=0.01, hi=3600.0, unit="s", doc="back-off doubles up to this")
    stop_timeout: float = option(5.0, lo=0.1, hi=60.0, unit="s", doc="SIGTERM then SIGKILL after this")


@dataclass(frozen=True)
class VioAdapterOptions:
    """The VIO adapter process."""

    openvins: OpenVinsOptions = option(OpenVinsOptions(), doc="OpenVINS input")
    supervisor: SupervisorOptions = option(SupervisorOptions(), doc="child processes")
    status_period: float = option(1.0, lo=0.05, hi=60.0, unit="s", doc="tracking status published this often")
    drop_log_interval: float = option(5.0, lo=0.0, hi=3600.0, unit="s", doc="one log line per drop reason per this")
