"""``monospheres bench viewpoint-clearance``: how near sampled viewpoints lie to the true surfaces.

Flies one lockstep exploration for ``--time`` simulated seconds, then samples ``--samples`` viewpoints on
that map with each of the ``--margins`` values of ``exploration.viewpoint_margin`` (every frontier an
anchor, no blocking, the same random stream for each margin). For each margin it reports how many
samples were valid and their true clearance: the world's signed distance (m) of their positions,
taken in the true frame. The vehicle touches a surface at a clearance of ``mapping.vehicle_radius``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from threadpoolctl import threadpool_limits

from monospheres_daemon.config import load_settings
from monospheres_daemon.exploration.options import ExplorationOptions
from monospheres_daemon.exploration.sphere_graph_planner import SphereGraph
from monospheres_daemon.exploration.viewpoints import ViewpointCandidates, sample_viewpoints
from monospheres_daemon.geometry import FloatArray, RigidTransform
from monospheres_daemon.mapping.snapshot import MapSnapshot
from monospheres_daemon.sim.lockstep import LockstepLoop
from monospheres_daemon.sim.world import World, load_world

#: Clearances above contact (m) whose shares are reported besides contact itself.
NEAR = (0.2, 0.5)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--world", default="rooftops", help="world name or file")
    parser.add_argument("--seed", type=int, default=0, help="seed of the run")
    parser.add_argument("--time", type=float, default=600.0, help="simulated seconds flown before sampling")
    parser.add_argument("--margins", type=float, nargs="+", default=[0.0, 0.5, 1.0, 1.5],
                        help="viewpoint margins compared (m)")
    parser.add_argument("--samples", type=int, default=40_000, help="viewpoint samples per margin")
    parser.add_argument("--config", type=Path, default=None, help="user config overlaid on config/default.yaml")
    parser.add_argument("--out", type=Path, help="write the results as JSON to this file")


@dataclass(frozen=True)
class ViewpointClearance:
    """True clearance of the valid viewpoints sampled with one margin.

    Attributes:
        margin: ``viewpoint_margin`` used (m).
        valid: valid viewpoints among the samples.
        in_contact: share (0..1) with a clearance below the vehicle radius.
        near: share with a clearance below the vehicle radius plus each of :data:`NEAR` (m).
        min_m, median_m: least and median clearance (m); NaN without valid viewpoints.
    """

    margin: float
    valid: int
    in_contact: float
    near: tuple[float, ...]
    min_m: float
    median_m: float


def viewpoint_clearance(snapshot: MapSnapshot, world: World, T_vio_world: RigidTransform, position: FloatArray,
                        options: ExplorationOptions, vehicle_radius: float, margin: float, samples: int,
                        seed: int = 0) -> ViewpointClearance:
    """Sample viewpoints on ``snapshot`` (VIO frame) reachable from ``position`` and measure them in ``world``.

    ``T_vio_world`` is the estimator's frame against the true one (the simulator's drift).
    """
    opts = dataclasses.replace(options, viewpoint_margin=margin, viewpoint_samples=samples)
    graph = SphereGraph(snapshot, opts, vehicle_radius)
    search = graph.search(np.asarray(position, dtype=np.float64))
    frontiers = snapshot.frontiers
    candidates = ViewpointCandidates.empty() if search is None or len(frontiers) == 0 else sample_viewpoints(
        graph, search, frontiers, cKDTree(frontiers), np.arange(len(frontiers)), opts, world.bounds, None,
        np.random.default_rng(seed))
    if len(candidates) == 0:
        return ViewpointClearance(margin, 0, 0.0, tuple(0.0 for _ in NEAR), float("nan"), float("nan"))
    clearance = world.signed_distance(T_vio_world.inverse().apply(candidates.positions))
    return ViewpointClearance(
        margin=margin,
        valid=len(candidates),
        in_contact=float(np.mean(clearance < vehicle_radius)),
        near=tuple(float(np.mean(clearance < vehicle_radius + d)) for d in NEAR),
        min_m=float(clearance.min()),
        median_m=float(np.median(clearance)),
    )


def run(args: argparse.Namespace) -> int:
    settings = load_settings(args.config)
    world = load_world(args.world)
    loop = LockstepLoop(settings, world, args.seed)
    with threadpool_limits(1):
        flown = loop.run(args.time)
        snapshot = loop.map.snapshot()
        position = loop.sensor.odometry(loop.dynamics.state).T_world_body.translation
        rows = [viewpoint_clearance(snapshot, world, loop.sensor.drift(), position, settings.exploration,
                                    loop.vehicle_radius, m, args.samples, args.seed) for m in args.margins]
    print(f"{world.name} seed {args.seed} after {flown.sim_seconds:.0f} s ({flown.end_reason}): "
          f"{len(snapshot.sphere_radii)} spheres, {len(snapshot.frontiers)} frontiers; contact at "
          f"{loop.vehicle_radius:.2f} m")
    for r in rows:
        near = "  ".join(f"< +{d:.1f} m {100 * s:5.2f} %" for d, s in zip(NEAR, r.near, strict=True))
        print(f"  margin {r.margin:4.2f} m: valid {r.valid:6d}  in contact {100 * r.in_contact:5.2f} %  {near}  "
              f"min {r.min_m:5.2f} m  median {r.median_m:5.2f} m")
    if args.out is not None:
        result = {
            "world": world.name, "seed": args.seed, "sim_seconds": flown.sim_seconds, "end_reason": flown.end_reason,
            "spheres": len(snapshot.sphere_radii), "frontiers": len(snapshot.frontiers),
            "vehicle_radius_m": loop.vehicle_radius, "samples": args.samples,
            "margins": [dataclasses.asdict(r) for r in rows],
        }
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
        print(f"  wrote {args.out}")
    return 0
