"""``monospheres sim``: closed-loop exploration in SITL, then a report.

    monospheres sim [--world earthquake] [--duration 300] [--seed 0] [--out runs/sim-earthquake] [--autopilot px4]

Starts the project's SITL vehicle (as PX4, or as ArduCopter with ``--autopilot ardupilot``: then the daemon flies
its ArduPilot backend in GUIDED), the simulated VIO adapter and the daemon as three processes talking real MAVLink
and real zenoh on 127.0.0.1 (free ports chosen per run, see :mod:`monospheres_daemon.sitl_stack`), shows a
one-line status while the daemon explores for ``--duration`` seconds after take-off (the mission time limit),
waits until the vehicle has returned and landed, stops every process by PID and writes ``OUT/run.json`` (the keys
of ``monospheres bench explore`` plus ``landed_home_error_m``, ``final_state`` and ``autopilot``), pictures and
``trajectory.csv`` (the true positions).
Exit code 0 when the mission ended LANDED without a ground-truth collision, 1 otherwise, 2 on bad options.

``monospheres sim render WORLD -o x.png`` draws a world (:mod:`monospheres_daemon.commands.sim_render`).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from monospheres_daemon.config import load_settings, read_yaml
from monospheres_daemon.ground_station_commands import decode_reply, encode_request
from monospheres_daemon.mapping.snapshot import MapSnapshot
from monospheres_daemon.options import ConfigError
from monospheres_daemon.process_group import ChildStartError
from monospheres_daemon.sim.metrics import ExploredArea, RunRecord, explored_volume
from monospheres_daemon.sim.world import World, load_world
from monospheres_daemon.sitl_stack import Operator, SitlStack, StackSpec, TelemetryMonitor

log = logging.getLogger(__name__)

DEFAULT_WORLD = "earthquake"
DEFAULT_DURATION = 180.0
#: Mission states after which the daemon no longer flies the vehicle.
FINAL_STATES = frozenset({"landed", "taken_over", "abort"})
#: Time allowed for start-up, take-off, the flight home and landing on top of ``--duration`` (s).
OVERHEAD_ALLOWANCE = 180.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--world", default=DEFAULT_WORLD, help=f"world name or file (default {DEFAULT_WORLD})")
    parser.add_argument("--duration", type=float, default=DEFAULT_DURATION,
                        help=f"exploration time after take-off before going home [s] (default {DEFAULT_DURATION:.0f})")
    parser.add_argument("--seed", type=int, default=0, help="seed of landmarks, disturbances and planning")
    parser.add_argument("--out", type=Path, help="report directory (default runs/sim-<world>-<time>)")
    parser.add_argument("--autopilot", choices=["px4", "ardupilot"], default="px4",
                        help="autopilot the SITL vehicle imitates and the daemon's backend (default px4)")
    parser.add_argument("--config", type=Path,
                        help="extra daemon settings merged over config/sim.yaml (or config/ardupilot_sitl.yaml)")
    parser.add_argument("--no-progress", action="store_true", help="no status line (logs only)")


@dataclass
class Flight:
    """What one SITL run observed; filled while it flies."""

    world: World
    started_at: float = field(default_factory=time.monotonic)
    exploring_at: float | None = None
    landed_at: float | None = None
    final_state: str = "unknown"
    area: ExploredArea | None = None
    area_series: list[tuple[float, float]] = field(default_factory=list)  # (s since start, m^2)
    return_home_sent: bool = False

    def __post_init__(self) -> None:
        self.area = ExploredArea(self.world.bounds)

    def add_map(self, snapshot: MapSnapshot) -> None:
        """Accumulate the explored area (zenoh thread; map telemetry carries decimated obstacle points)."""
        assert self.area is not None
        self.area.add_snapshot(snapshot)
        self.area_series.append((time.monotonic() - self.started_at, self.area.area))


def send_command(monitor: TelemetryMonitor, command: str, timeout: float = 3.0) -> bool:
    """Send one ground-station command (queryable ``cmd/<command>``); True if the daemon accepted it."""
    replies = monitor.session.get(f"{monitor.keys.cmd}/{command}", payload=encode_request(None), timeout=timeout)
    for reply in replies:
        if reply.ok is not None:
            _, _, answer = decode_reply(reply.ok.payload.to_bytes())
            log.info("%s: %s %s", command, "accepted" if answer.accepted else "refused", answer.reason)
            return answer.accepted
    return False


def status_line(monitor: TelemetryMonitor, flight: Flight, operator: Operator) -> str:
    state = monitor.state()
    area = flight.area.area if flight.area is not None else 0.0
    battery = state.battery if state is not None else math.nan
    mode = operator.mode.name if operator.mode is not None else "?"
    explored = 0.0 if flight.exploring_at is None else time.monotonic() - flight.exploring_at
    return (f"{monitor.mission_state():<10} mode {mode:<12} explored {explored:5.0f} s  A {area:6.0f} m²  "
            f"battery {battery * 100:3.0f} %")


def fly(stack: SitlStack, monitor: TelemetryMonitor, operator: Operator, flight: Flight, duration: float,
        progress: bool = True, timeout: float | None = None) -> None:
    """Watch the mission until it ends (landed, taken over, aborted, the daemon died, or ``timeout``).

    The daemon returns home by itself at its mission time limit (``duration`` after take-off); if it is still
    exploring 10 s later, the ``return_home`` ground-station command is sent.
    """
    deadline = time.monotonic() + (timeout if timeout is not None else duration + OVERHEAD_ALLOWANCE)
    last_print = 0.0
    while time.monotonic() < deadline:
        state = monitor.mission_state()
        now = time.monotonic()
        if state == "exploring" and flight.exploring_at is None:
            flight.exploring_at = now
            log.info("exploring: returning home after %.0f s", duration)
        if (state == "exploring" and flight.exploring_at is not None and not flight.return_home_sent
                and now - flight.exploring_at > duration + 10.0):
            flight.return_home_sent = True
            send_command(monitor, "return_home")
        if state in FINAL_STATES:
            flight.final_state = state
            flight.landed_at = now if state == "landed" else None
            break
        if not stack.alive("daemon"):
            flight.final_state = "daemon_died"
            log.error("the daemon exited:\n%s", stack.group.children["daemon"].log_tail())
            break
        if progress and now - last_print >= 0.5:
            last_print = now
            sys.stderr.write("\r" + status_line(monitor, flight, operator))
            sys.stderr.flush()
        time.sleep(0.1)
    else:
        flight.final_state = f"timeout ({monitor.mission_state()})"
    if progress:
        sys.stderr.write("\r" + status_line(monitor, flight, operator) + "\n")


def summarise(flight: Flight, monitor: TelemetryMonitor, operator: Operator, vehicle_radius: float,
              seed: int) -> tuple[dict[str, Any], MapSnapshot, np.ndarray, np.ndarray]:
    """The run summary (``run.json``), the last map, and the true trajectory: stamps ``(N,)``, positions ``(N, 3)``."""
    world = flight.world
    stamps, truth = operator.truth()
    record = RunRecord(world.name, vehicle_radius)
    airborne = truth[:, 2] - world.ground_height > vehicle_radius if len(truth) else np.zeros(0, dtype=bool)
    for t, p in zip(stamps[airborne], truth[airborne], strict=True):  # take-off and landing touch the ground
        record.add(float(t), p, world)
    snapshot = monitor.latest_map or _empty_snapshot()
    home_error = (float(np.linalg.norm(truth[-1, :2] - truth[0, :2])) if len(truth) else math.nan)
    state = monitor.state()
    end = flight.landed_at or time.monotonic()
    series_t = [t for t, _ in flight.area_series]
    summary: dict[str, Any] = {
        "world": world.name,
        "seed": seed,
        "method": "full",
        "explored_area_m2": flight.area.area if flight.area is not None else 0.0,
        "explored_volume_m3": explored_volume(snapshot.sphere_centers, snapshot.sphere_radii, world.bounds),
        "collided": record.collisions > 0,
        "collisions": record.collisions,
        "min_clearance_m": float(world.signed_distance(truth[airborne]).min()) if airborne.any() else math.nan,
        "end_reason": flight.final_state,
        "final_state": flight.final_state,
        "landed_home_error_m": home_error,
        "sim_seconds": float(stamps[-1] - stamps[0]) if len(stamps) else 0.0,
        "wall_seconds": end - flight.started_at,
        "exploring_seconds": (end - flight.exploring_at) if flight.exploring_at is not None else 0.0,
        "path_length_m": float(np.linalg.norm(np.diff(truth, axis=0), axis=1).sum()) if len(truth) else 0.0,
        "max_altitude_m": float(truth[:, 2].max() - world.ground_height) if len(truth) else 0.0,
        "spheres": len(snapshot.sphere_radii),
        "obstacle_points": len(snapshot.obstacle_points),
        "frontiers": len(snapshot.frontiers),
        "map_snapshots_received": len(monitor.maps),
        "counters": dict(state.counters) if state is not None else {},
        "events": monitor.event_texts()[-50:],
        "series": {"stamp": series_t, "explored_area_m2": [a for _, a in flight.area_series]},
    }
    return summary, snapshot, stamps, truth


def _empty_snapshot() -> MapSnapshot:
    z3, z1 = np.zeros((0, 3)), np.zeros(0)
    return MapSnapshot(0.0, 0, z3, z1, np.zeros((0, 2), dtype=np.int64), z3, z1, z3)


def run(args: argparse.Namespace) -> int:
    if not args.duration > 0:
        print("monospheres sim: --duration must be positive", file=sys.stderr)
        return 2
    try:
        world = load_world(args.world)
        settings = load_settings()
        overrides = read_yaml(args.config) if args.config else {}
    except (ConfigError, ValueError) as e:
        print(f"monospheres sim: {e}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / f"sim-{world.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    spec = StackSpec(world=args.world, out_dir=out, seed=args.seed, autopilot=args.autopilot,
                     mission_time_limit=args.duration, overrides=overrides)
    flight = Flight(world)
    with SitlStack(spec) as stack:
        log.info("SITL run in %s (logs in %s), ports %s", out, stack.group.log_dir, stack.ports)
        try:
            stack.start_vehicle_and_vio()
            operator = Operator(stack.ports.control)
            stack.start_daemon()
            monitor = TelemetryMonitor(stack.zenoh_endpoints(), spec.vehicle_id, on_map=flight.add_map)
        except ChildStartError as e:
            log.error("%s", e)
            return 1
        try:
            if not monitor.wait_for(lambda: monitor.state() is not None or not stack.alive("daemon"), 60.0):
                log.error("no telemetry from the daemon within 60 s")
            fly(stack, monitor, operator, flight, args.duration, progress=not args.no_progress)
            summary, snapshot, stamps, truth = summarise(flight, monitor, operator, settings.mapping.vehicle_radius,
                                                 args.seed)
            summary["autopilot"] = args.autopilot
        finally:
            stack.stop()
            monitor.close()
            operator.close()
    from monospheres_daemon.sim.run_report import write_report

    paths = write_report(out, summary, snapshot, truth, [], [], world)
    paths.append(out / "trajectory.csv")
    np.savetxt(paths[-1], np.column_stack([stamps, truth]), delimiter=",", fmt="%.3f",
               header="t_s,x_m,y_m,z_m (true position, world ENU)")
    print(f"{world.name}: {summary['final_state']}, explored {summary['explored_area_m2']:.0f} m² and "
          f"{summary['explored_volume_m3']:.0f} m³ in {summary['exploring_seconds']:.0f} s, path "
          f"{summary['path_length_m']:.0f} m, landed {summary['landed_home_error_m']:.2f} m from take-off, "
          f"collided: {summary['collided']}")
    for p in paths:
        print(f"wrote {p}")
    return 0 if summary["final_state"] == "landed" and not summary["collided"] else 1
