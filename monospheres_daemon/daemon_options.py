"""Options of the daemon process: identity, zenoh endpoints, workers, watchdog, shutdown, telemetry rates."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from monospheres_daemon.options import option
from monospheres_daemon.wire import DEFAULT_VEHICLE_ID


@dataclass(frozen=True)
class TelemetryRates:
    """How often telemetry goes out (zenoh, congestion control DROP, lower priority than VIO input)."""

    state_rate: float = option(5.0, lo=0.1, hi=100.0, unit="Hz", doc="mission and vehicle state")
    pose_rate: float = option(15.0, lo=0.1, hi=200.0, unit="Hz", doc="vehicle pose and velocity")
    map_rate: float = option(1.0, lo=0.01, hi=20.0, unit="Hz", doc="map snapshots")
    map_max_obstacle_points: int = option(5000, lo=0, hi=1_000_000,
                                          doc="map telemetry carries at most this many obstacle points (decimated)")


@dataclass(frozen=True)
class DaemonOptions:
    """The ``monospheres run`` process."""

    vehicle_id: str = option(DEFAULT_VEHICLE_ID, doc="key prefix monospheres/<vehicle_id>/...")
    zenoh_config: str = option("", doc="zenoh json5 file (empty: a peer on zenoh_listen / zenoh_connect)")
    zenoh_listen: tuple[str, ...] = option(("tcp/127.0.0.1:7447",), doc="zenoh listen endpoints (loopback by default)")
    zenoh_connect: tuple[str, ...] = option((), doc="zenoh endpoints to connect to")
    autostart: bool = option(False, doc="start the mission without a ground-station command (SITL)")
    bounds_lo: tuple[float, float, float] = option((-50.0, -50.0, -1.0), lo=-100_000.0, hi=100_000.0, unit="m",
                                                   doc="exploration box, low corner (world ENU)")
    bounds_hi: tuple[float, float, float] = option((50.0, 50.0, 20.0), lo=-100_000.0, hi=100_000.0, unit="m",
                                                   doc="exploration box, high corner (world ENU)")
    bounds_from_sim_world: bool = option(False, doc="take the exploration box from sim.world instead (SITL)")
    seed: int = option(0, lo=0, hi=2**31 - 1, doc="seed of the map and the viewpoint sampling")
    mapping_rate: float = option(10.0, lo=0.1, hi=100.0, unit="Hz",
                                 doc="at most this many map updates per second (newest frame, when the worker is idle)")
    home_plan_period: float = option(1.0, lo=0.1, hi=60.0, unit="s",
                                     doc="the path home is re-planned this often (battery estimate, return)")
    checkpoint_period: float = option(10.0, lo=0.5, hi=3600.0, unit="s", doc="the map worker saves the map this often")
    worker_hang_timeout: float = option(1.0, lo=0.1, hi=60.0, unit="s", doc="a request unanswered this long: hung")
    worker_startup_timeout: float = option(30.0, lo=1.0, hi=600.0, unit="s", doc="a worker not ready after this: down")
    worker_restart_delay: float = option(0.5, lo=0.0, hi=60.0, unit="s", doc="wait this long before a restart")
    command_retry_interval: float = option(1.0, lo=0.05, hi=60.0, unit="s",
                                           doc="arm / take-off / land / offboard start retried this often")
    watchdog_stall: float = option(0.3, lo=0.05, hi=10.0, unit="s",
                                   doc="control loop silent this long while streaming: emergency hold")
    shutdown_action: Literal["hold", "land"] = option("hold", doc="on SIGTERM in flight: autopilot hold or land")
    shutdown_timeout: float = option(5.0, lo=0.5, hi=60.0, unit="s", doc="longest wait per shutdown step")
    telemetry: TelemetryRates = option(TelemetryRates(), doc="telemetry rates")
