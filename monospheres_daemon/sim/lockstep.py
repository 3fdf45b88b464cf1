"""The lockstep closed loop: simulator and autonomy core in one process on a simulated clock.

world + sparse-VIO sensor + dynamics  ->  SphereMap  ->  PlanningCycle (Explorer)  ->  ExplorationPilot
(tracker, live-cloud stop, geofence)  ->  dynamics, at the configured rates (VIO frames 20 Hz, mapping
at ``sim.lockstep.mapping_rate``, planning at ``sim.lockstep.planning_rate``, control at
``control.rate``). It is the same core the daemon runs, without processes or links, faster than real
time, for experiment tables. A run ends at the time limit, at the first ground-truth collision (as in
the paper) or when exploration is done.

The autonomy works in the VIO's frame (planning on the estimated pose, setpoints in that frame) and the
dynamics fly the truth: each setpoint is mapped through the sensor's drift into the true frame, as an
autopilot fusing the VIO would fly it. With the default zero drift the frames coincide.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from monospheres_daemon.config import Settings
from monospheres_daemon.control.exploration_pilot import ExplorationPilot, PilotState
from monospheres_daemon.control.setpoint import Setpoint
from monospheres_daemon.exploration.explorer import Explorer
from monospheres_daemon.exploration.planning_cycle import CycleStatus, PlanningCycle
from monospheres_daemon.exploration.viewpoint_blocking import Viewpoint
from monospheres_daemon.geometry import RigidTransform
from monospheres_daemon.mapping.snapshot import MapSnapshot
from monospheres_daemon.mapping.sphere_map import SphereMap
from monospheres_daemon.sim.battery import Battery
from monospheres_daemon.sim.dynamics import MulticopterDynamics
from monospheres_daemon.sim.metrics import ExploredArea, RunRecord, explored_volume
from monospheres_daemon.sim.options import camera_model
from monospheres_daemon.sim.sensor import SparseVioSensor
from monospheres_daemon.sim.world import World


@dataclass(frozen=True)
class Ablations:
    """The paper's ablation switches (all False = the full method)."""

    no_fff: bool = False
    no_dbof: bool = False
    no_ovde: bool = False
    no_vpb: bool = False

    def apply(self, settings: Settings) -> Settings:
        """``settings`` with the ablated components switched off."""
        s = settings
        if self.no_fff:
            s = dataclasses.replace(s, control=dataclasses.replace(s.control, forward_facing=False))
        if self.no_dbof:
            s = dataclasses.replace(s, mapping=dataclasses.replace(s.mapping, dbof_enabled=False))
        if self.no_ovde:
            ovde = dataclasses.replace(s.mapping.ovde, enabled=False)
            s = dataclasses.replace(s, mapping=dataclasses.replace(s.mapping, ovde=ovde))
        if self.no_vpb:
            s = dataclasses.replace(s, exploration=dataclasses.replace(s.exploration, blocking_enabled=False))
        return s

    @property
    def label(self) -> str:
        names = [f.name.replace("_", "-") for f in dataclasses.fields(self) if getattr(self, f.name)]
        return "+".join(names) or "full"


@dataclass
class StageTimes:
    """Wall-clock compute time per stage (ms), one sample per call."""

    samples: dict[str, list[float]] = field(default_factory=dict)

    def add(self, stage: str, ms: float) -> None:
        self.samples.setdefault(stage, []).append(ms)

    def summary(self) -> dict[str, dict[str, float]]:
        out = {}
        for stage, xs in self.samples.items():
            a = np.asarray(xs)
            out[stage] = {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
                          "max": float(a.max()), "count": len(a)}
        return out


@dataclass
class LockstepResult:
    """Everything one run produced (the report module turns it into run.json and pictures)."""

    world: str
    seed: int
    ablations: Ablations
    record: RunRecord
    snapshot: MapSnapshot
    trajectory: np.ndarray
    visited: list[Viewpoint]
    blocked: list[Viewpoint]
    end_reason: str
    sim_seconds: float
    wall_seconds: float
    explored_area_m2: float
    explored_volume_m3: float
    collided: bool
    stage_times: StageTimes
    counters: dict[str, int]

    def summary(self) -> dict[str, Any]:
        """The JSON-ready run summary (keys as in ``run.json``)."""
        rec = self.record.to_dict()
        return {
            "world": self.world,
            "seed": self.seed,
            "method": self.ablations.label,
            "explored_area_m2": self.explored_area_m2,
            "explored_volume_m3": self.explored_volume_m3,
            "collided": self.collided,
            "end_reason": self.end_reason,
            "sim_seconds": self.sim_seconds,
            "wall_seconds": self.wall_seconds,
            "realtime_factor": self.sim_seconds / max(self.wall_seconds, 1e-9),
            "path_length_m": rec["path_length_m"],
            "energy_wh": rec["energy_wh"],
            "spheres": len(self.snapshot.sphere_radii),
            "obstacle_points": len(self.snapshot.obstacle_points),
            "frontiers": len(self.snapshot.frontiers),
            "viewpoints_visited": len(self.visited),
            "viewpoints_blocked": len(self.blocked),
            "counters": self.counters,
            "compute_ms": self.stage_times.summary(),
            "series": {
                "stamp": rec["series"]["stamp"],
                "explored_area_m2": rec["series"]["area_m2"],
                "explored_volume_m3": rec["series"]["volume_m3"],
            },
        }


class LockstepLoop:
    """One exploration run of ``world`` with ``settings`` (ablations already applied)."""

    def __init__(self, settings: Settings, world: World, seed: int, ablations: Ablations = Ablations(),
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.settings = ablations.apply(settings)
        self.world = world
        self.seed = seed
        self.ablations = ablations
        self._clock = clock
        s = self.settings
        self.vehicle_radius = s.mapping.vehicle_radius
        self.sensor = SparseVioSensor(world, camera_model(s.sim.camera), s.sim.sensor, seed)
        self.dynamics = MulticopterDynamics(s.sim.dynamics, world.start_position, world.start_yaw, seed,
                                            ground_height=world.ground_height)
        self.battery = Battery(s.sim.battery)
        self.map = SphereMap(s.mapping, seed, clock)
        goal_box = world.bounds.shrink(s.control.geofence_margin)  # goals the geofence lets the vehicle reach
        self.explorer = Explorer(s.exploration, goal_box, self.vehicle_radius, seed, clock)
        self.cycle = PlanningCycle(self.explorer, s.exploration.cycle)
        self.pilot = ExplorationPilot(s.control, world.bounds)
        state = self.dynamics.state
        self.pilot.reset(state.position, state.velocity, state.yaw)
        self.times = StageTimes()
        self.counters: dict[str, int] = {"frames": 0, "map_updates": 0, "plans": 0, "collision_stops": 0,
                                         "refused_paths": 0, "goals": 0}
        self.visited: list[Viewpoint] = []

    def run(self, duration_s: float, progress: Callable[[float, float], None] | None = None) -> LockstepResult:
        """Fly for ``duration_s`` simulated seconds; ``progress(sim_time, area)`` is called once per second."""
        s = self.settings
        lk = s.sim.lockstep
        dt = 1.0 / s.control.rate
        steps = int(round(duration_s / dt))
        frame_every = max(int(round(s.control.rate / s.sim.frame_rate)), 1)
        map_every = frame_every if lk.mapping_rate <= 0 else max(int(round(s.control.rate / lk.mapping_rate)), 1)
        plan_every = max(int(round(s.control.rate / lk.planning_rate)), 1)
        metric_every = max(int(round(lk.metrics_period / dt)), 1)
        volume_every = max(int(round(lk.volume_period / dt)), 1)
        area = ExploredArea(self.world.bounds)
        record = RunRecord(self.world.name, self.vehicle_radius)
        trajectory = []
        snapshot = self.map.snapshot()
        frame = None
        volume = 0.0
        end_reason = "time limit"
        collided = False
        wall0 = self._clock()
        t = 0.0
        for k in range(1, steps + 1):
            t = k * dt
            c0 = self._clock()
            setpoint = self.pilot.step(t)
            self.times.add("control", (self._clock() - c0) * 1e3)
            state = self.dynamics.step(_setpoint_in_truth(setpoint, self.sensor.drift()), dt)
            self.battery.step(self.dynamics.thrust_ratio, dt)
            if k % frame_every == 0:
                frame = self.sensor.observe_state(state)
                self.counters["frames"] += 1
                c0 = self._clock()
                verdict = self.pilot.check(frame.positions, t)
                self.times.add("safety", (self._clock() - c0) * 1e3)
                if verdict.stopped:
                    self.counters["collision_stops"] += 1
                    self.cycle.abandon_goal(block=False)
            if frame is not None and k % map_every == 0:
                report = self.map.update(frame)
                self.times.add("mapping", report.total_ms)
                self.counters["map_updates"] += 1
                snapshot = self.map.snapshot()
            if k % plan_every == 0:
                c0 = self._clock()
                estimate = self.sensor.odometry(state).T_world_body
                decision = self.cycle.step(snapshot, estimate.translation, estimate.yaw(), t)
                self.times.add("planning", (self._clock() - c0) * 1e3)
                self.counters["plans"] += 1
                if decision.reached is not None:
                    self.visited.append(decision.reached)
                if decision.new_goal:
                    self.counters["goals"] += 1
                if decision.status == CycleStatus.DONE:
                    end_reason = "exploration done"
                    break
                if decision.status == CycleStatus.FOLLOW and decision.path is not None:
                    heading = decision.viewpoint.heading if decision.viewpoint is not None else None
                    if not self.pilot.follow(decision.path.waypoints, heading, t):
                        self.counters["refused_paths"] += 1
                        self.cycle.abandon_goal(block=True)
                elif decision.status == CycleStatus.HOLD and self.pilot.state == PilotState.FOLLOWING:
                    self.pilot.hold()
            if k % metric_every == 0:
                area.add_snapshot(snapshot)
                if k % volume_every == 0:
                    volume = explored_volume(snapshot.sphere_centers, snapshot.sphere_radii, self.world.bounds,
                                             lk.volume_resolution)
                trajectory.append(state.position.copy())
                contact = record.add(t, state.position, self.world, area=area.area, volume=volume,
                                     battery_remaining=self.battery.remaining, energy_wh=self.battery.energy_used_wh)
                if progress is not None:
                    progress(t, area.area)
            else:
                contact = self.world.collides(state.position, self.vehicle_radius)
            if contact:
                collided = True
                _, texture = self.world.nearest_surface_texture(state.position)
                kind = "a textureless surface" if texture == 0.0 else f"a surface with {texture:g} features/m2"
                end_reason = f"collision at t={t:.1f} s with {kind} at {np.round(state.position, 1).tolist()}"
                record.add(t, state.position, self.world, area=area.area, volume=volume)
                break
        area.add_snapshot(snapshot)
        volume = explored_volume(snapshot.sphere_centers, snapshot.sphere_radii, self.world.bounds,
                                 lk.volume_resolution)
        self.counters["refused_paths"] += self.pilot.refused_paths
        self.counters.update({f"moves_{kind}": n for kind, n in self.cycle.moves.items()})
        return LockstepResult(
            world=self.world.name, seed=self.seed, ablations=self.ablations, record=record, snapshot=snapshot,
            trajectory=np.asarray(trajectory).reshape(-1, 3), visited=list(self.visited),
            blocked=list(self.explorer.blocked_viewpoints), end_reason=end_reason, sim_seconds=t,
            wall_seconds=self._clock() - wall0, explored_area_m2=area.area, explored_volume_m3=volume,
            collided=collided, stage_times=self.times, counters=dict(self.counters),
        )


def _setpoint_in_truth(sp: Setpoint, T_vio_world: RigidTransform) -> Setpoint:
    """A setpoint given in the VIO's drifted frame, expressed in the true world frame."""
    if np.allclose(T_vio_world.rotation, np.eye(3)) and not T_vio_world.translation.any():
        return sp
    T = T_vio_world.inverse()
    return Setpoint(T.apply(sp.position), T.rotation @ sp.velocity, T.rotation @ sp.acceleration,
                    sp.yaw + T.yaw(), sp.yaw_rate)
