"""``monospheres bench mapping``: time the sphere-map update on a deterministic synthetic flight.

The flight (``mapping_scene``) crosses a field of textured boxes; every frame goes through
:meth:`SphereMap.update` with the default mapping options, timed by the map's own stage timer.
BLAS runs single-threaded (threadpoolctl), as in the mapping worker. ``--cpu-clock`` times with the
thread's CPU clock instead of wall time, which other jobs on a shared machine disturb much less.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from monospheres_daemon.bench.mapping_scene import camera_poses, generate_scene, vio_frames
from monospheres_daemon.config import load_settings
from monospheres_daemon.mapping.sphere_map import SphereMap

#: Map-size buckets (spheres) for ``update_ms_by_size``.
_BUCKET = 500


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=int, default=2000, help="frames to integrate (default 2000)")
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON to this file")
    parser.add_argument("--seed", type=int, default=0, help="scene, noise and sampling seed")
    parser.add_argument("--config", type=Path, default=None, help="settings file overlaid on config/default.yaml")
    parser.add_argument("--xi", type=float, default=None, help="override the obstacle resolution xi (m)")
    parser.add_argument(
        "--cpu-clock", action="store_true", help="time with the thread's CPU time (time.thread_time), not wall time"
    )


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    if len(a) == 0:
        return {"median": 0.0, "p95": 0.0, "max": 0.0}
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def run(args: argparse.Namespace) -> int:
    options = load_settings(args.config).mapping
    if args.xi is not None:
        options = dataclasses.replace(options, xi=args.xi)
    scene = generate_scene(args.seed)
    poses = camera_poses(args.frames)
    clock = time.thread_time if args.cpu_clock else time.perf_counter
    smap = SphereMap(options, seed=args.seed, clock=clock)
    totals: list[float] = []
    stages: dict[str, list[float]] = {}
    by_size: dict[int, list[float]] = {}
    print(
        f"mapping bench: {args.frames} frames, {len(scene.landmarks)} landmarks, {len(scene.box_lo)} boxes, "
        f"xi {options.xi} m, {'thread CPU' if args.cpu_clock else 'wall'} clock"
    )
    with threadpool_limits(limits=1):
        for k, frame in enumerate(vio_frames(scene, poses, args.seed), start=1):
            report = smap.update(frame)
            totals.append(report.total_ms)
            for stage, ms in report.timings_ms.items():
                stages.setdefault(stage, []).append(ms)
            by_size.setdefault(report.spheres // _BUCKET * _BUCKET, []).append(report.total_ms)
            if k % 100 == 0 or k == args.frames:
                window = _stats(totals[-100:])
                parts = "  ".join(
                    f"{s} {np.median(v[-100:]):.2f}/{np.percentile(v[-100:], 95):.2f}/{max(v[-100:]):.2f}"
                    for s, v in stages.items()
                )
                print(
                    f"frame {k:5d}: update median {window['median']:.2f} p95 {window['p95']:.2f} "
                    f"max {window['max']:.2f} ms | spheres {report.spheres} edges {report.edges} "
                    f"obstacles {report.obstacle_points} frontiers {report.frontiers}"
                )
                print(f"             stages median/p95/max ms: {parts}")
    snap = smap.snapshot()
    result = {
        "frames": args.frames,
        "seed": args.seed,
        "xi": options.xi,
        "clock": "thread_cpu" if args.cpu_clock else "wall",
        "update_ms": _stats(totals),
        "stages": {s: _stats(v) for s, v in stages.items()},
        "spheres": len(snap.sphere_radii),
        "edges": len(snap.edges),
        "obstacle_points": len(snap.obstacle_points),
        "frontiers": len(snap.frontiers),
        "update_ms_by_size": {
            f"{lo}-{lo + _BUCKET - 1} spheres": _stats(v)["median"] for lo, v in sorted(by_size.items())
        },
    }
    u = result["update_ms"]
    print(f"update ms: median {u['median']:.2f} p95 {u['p95']:.2f} max {u['max']:.2f}")
    print(f"final map: {result['spheres']} spheres, {result['obstacle_points']} obstacle points")
    print("median update ms by map size: " + ", ".join(f"{k}: {v:.2f}" for k, v in result["update_ms_by_size"].items()))
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=2))
        print(f"wrote {args.out}")
    return 0
