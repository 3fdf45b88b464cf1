"""``monospheres bench sim``: how much faster than real time the simulator runs.

Flies the same circle (radius 6 m, 2 m/s, camera along the path) from each paper world's start with
the dynamics and battery at the dynamics rate, odometry at the odometry rate and sparse VIO frames at
the frame rate, and reports simulated seconds per wall-clock second (``realtime_factor``).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

PAPER_WORLDS = ("earthquake", "cave", "rooftops", "sparse")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--worlds", nargs="+", default=list(PAPER_WORLDS), help="world names or files")
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds per world")
    parser.add_argument("--config", type=Path, default=None, help="user config file overlaid on default.yaml")
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON")


def bench_world(name: str, duration: float, config: Path | None = None) -> dict[str, Any]:
    """Fly the benchmark circle in world ``name`` for ``duration`` simulated seconds."""
    from monospheres_daemon.config import load_settings
    from monospheres_daemon.control.setpoint import Setpoint
    from monospheres_daemon.sim.battery import Battery
    from monospheres_daemon.sim.dynamics import MulticopterDynamics
    from monospheres_daemon.sim.options import camera_model
    from monospheres_daemon.sim.sensor import SparseVioSensor
    from monospheres_daemon.sim.world import load_world

    sim = load_settings(config).sim
    t0 = time.perf_counter()
    world = load_world(name)
    sensor = SparseVioSensor(world, camera_model(sim.camera), sim.sensor, seed=sim.seed)
    setup_s = time.perf_counter() - t0
    dyn = MulticopterDynamics(
        sim.dynamics, world.start_position, world.start_yaw, seed=sim.seed, ground_height=world.ground_height
    )
    battery = Battery(sim.battery)
    radius, speed = 6.0, 2.0
    heading = world.start_yaw
    centre = world.start_position + radius * np.array([-math.sin(heading), math.cos(heading), 0.0])
    phase0 = heading - math.pi / 2
    omega = speed / radius
    dt = 1.0 / sim.dynamics_rate
    frame_period, odom_period = 1.0 / sim.frame_rate, 1.0 / sim.sensor.odometry_rate
    next_frame = next_odom = 0.0
    frames = points = depths_ok = 0
    steps = int(round(duration / dt))
    t1 = time.perf_counter()
    for k in range(steps):
        t = k * dt
        a = phase0 + omega * t
        pos = centre + radius * np.array([math.cos(a), math.sin(a), 0.0])
        vel = speed * np.array([-math.sin(a), math.cos(a), 0.0])
        acc = -speed * omega * np.array([math.cos(a), math.sin(a), 0.0])
        state = dyn.step(Setpoint(pos, vel, acc, a + math.pi / 2, omega), dt)
        battery.step(dyn.thrust_ratio, dt)
        if state.stamp + 1e-9 >= next_odom:
            sensor.odometry(state)
            next_odom += odom_period
        if state.stamp + 1e-9 >= next_frame:
            frame = sensor.observe_state(state)
            frames += 1
            points += len(frame)
            depths_ok += int((frame.quality < 2.0).sum())
            next_frame += frame_period
    wall = time.perf_counter() - t1
    return {
        "world": world.name,
        "simulated_s": steps * dt,
        "wall_s": wall,
        "realtime_factor": steps * dt / wall,
        "setup_s": setup_s,
        "landmarks": len(sensor.landmarks),
        "faces": len(world.mesh.faces),
        "frames": frames,
        "mean_points_per_frame": points / max(frames, 1),
        "mean_points_quality_below_2m": depths_ok / max(frames, 1),
        "energy_wh": battery.energy_used_wh,
    }


def run(args: argparse.Namespace) -> int:
    from threadpoolctl import threadpool_limits

    results = []
    with threadpool_limits(1):
        for name in args.worlds:
            r = bench_world(name, args.duration, args.config)
            results.append(r)
            print(
                f"{r['world']:>12}: {r['realtime_factor']:6.1f}x real time "
                f"({r['simulated_s']:.0f} s simulated in {r['wall_s']:.2f} s; setup {r['setup_s']:.2f} s; "
                f"{r['landmarks']} landmarks, {r['mean_points_per_frame']:.0f} points/frame)"
            )
    if args.out is not None:
        args.out.write_text(json.dumps({"benchmark": "sim", "results": results}, indent=2))
        print(f"wrote {args.out}")
    return 0
