"""``monospheres bench planning``: time exploration planning iterations on a synthetic maze map.

The map is deterministic: a grid maze (random spanning tree plus a few loops) of corridors filled with
intersecting spheres (radius 1.7 to 3.5 m, a room sphere at each junction), frontiers around a third of
the cells and obstacle points on the walls. Each iteration starts from another sphere, gets a fresh
snapshot object (so the sphere graph is rebuilt as after every map update), runs
:meth:`Explorer.plan` and marks the goal reached, so the blocked set grows as in a mission.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from threadpoolctl import threadpool_limits

from monospheres_daemon.exploration.explorer import Explorer, PlanStatus
from monospheres_daemon.exploration.options import ExplorationOptions
from monospheres_daemon.geometry import Box
from monospheres_daemon.mapping.snapshot import MapSnapshot

CELL = 10.0  # maze cell size [m]
VEHICLE_RADIUS = 0.8


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--spheres", type=int, default=2000, help="spheres in the synthetic map")
    parser.add_argument("--iterations", type=int, default=200, help="planning iterations timed")
    parser.add_argument("--seed", type=int, default=0, help="map and sampling seed")
    parser.add_argument("--no-vpb", action="store_true", help="disable viewpoint blocking")
    parser.add_argument("--out", type=Path, help="write the results as JSON to this file")


def maze_snapshot(spheres: int, seed: int = 0) -> MapSnapshot:
    """A cave-like maze of about ``spheres`` intersecting spheres with frontiers and obstacle points."""
    rng = np.random.default_rng(seed)
    n = max(int(np.sqrt(spheres / 13.0)), 2)
    cells = np.array([(x, y) for x in range(n) for y in range(n)])
    corridors = _maze_edges(n, rng)
    per_corridor = np.full(len(corridors), max(spheres - len(cells), 0) // len(corridors))
    per_corridor[: max(spheres - len(cells), 0) % len(corridors)] += 1
    z = rng.uniform(0.0, 3.0, size=len(cells)) + 2.0
    nodes = np.column_stack([cells * CELL, z])
    centers = [nodes]
    radii = [rng.uniform(3.0, 5.0, size=len(cells))]
    for (a, b), m in zip(corridors, per_corridor, strict=True):
        t = np.linspace(0.0, 1.0, m + 2)[1:-1]
        pts = nodes[a] + (nodes[b] - nodes[a]) * t[:, None]
        pts[:, :2] += rng.uniform(-0.4, 0.4, size=(len(t), 2))
        centers.append(pts)
        radii.append(rng.uniform(1.7, 3.5, size=len(t)))
    c = np.vstack(centers)[:spheres]
    r = np.concatenate(radii)[:spheres]
    pairs = cKDTree(c).query_pairs(2.0 * r.max(), output_type="ndarray")
    d = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1)
    edges = pairs[d < r[pairs[:, 0]] + r[pairs[:, 1]]]

    frontier_cells = rng.choice(len(cells), size=max(len(cells) // 3, 1), replace=False)
    direction = rng.normal(size=(len(frontier_cells) * 20, 3)) * [1.0, 1.0, 0.3]
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    owner = np.repeat(frontier_cells, 20)
    frontiers = nodes[owner] + direction * (radii[0][owner] + rng.uniform(0.5, 2.5, size=len(owner)))[:, None]

    wall = rng.normal(size=(len(c) * 3, 3))
    wall /= np.linalg.norm(wall, axis=1)[:, None]
    host = np.repeat(np.arange(len(c)), 3)
    obstacles = c[host] + wall * (r[host] + 0.2)[:, None]
    return MapSnapshot(
        stamp=0.0,
        version=1,
        sphere_centers=c,
        sphere_radii=r,
        edges=np.sort(edges, axis=1),
        obstacle_points=obstacles,
        obstacle_distances=np.full(len(obstacles), 5.0),
        frontiers=frontiers,
    )


def _maze_edges(n: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """A random spanning tree of the n x n grid (randomised DFS) plus about 15 % extra loop edges."""
    seen = np.zeros(n * n, dtype=bool)
    stack, edges = [0], []
    seen[0] = True
    while stack:
        cell = stack[-1]
        x, y = divmod(cell, n)
        options = [
            (x + dx) * n + (y + dy)
            for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))
            if 0 <= x + dx < n and 0 <= y + dy < n and not seen[(x + dx) * n + (y + dy)]
        ]
        if not options:
            stack.pop()
            continue
        nxt = options[rng.integers(len(options))]
        seen[nxt] = True
        edges.append((cell, nxt))
        stack.append(nxt)
    present = {tuple(sorted(e)) for e in edges}
    grid = [(x * n + y, x * n + y + 1) for x in range(n) for y in range(n - 1)]
    grid += [(x * n + y, (x + 1) * n + y) for x in range(n - 1) for y in range(n)]
    missing = [e for e in grid if e not in present]
    extra = rng.choice(len(missing), size=min(len(missing), int(0.15 * len(edges))), replace=False)
    return edges + [missing[i] for i in extra]


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=np.float64)
    if len(a) == 0:
        return {"median": 0.0, "p95": 0.0, "max": 0.0}
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def run(args: argparse.Namespace) -> int:
    with threadpool_limits(1):
        snapshot = maze_snapshot(args.spheres, args.seed)
        options = ExplorationOptions(blocking_enabled=not args.no_vpb)
        lo = snapshot.sphere_centers.min(axis=0) - 10.0
        hi = snapshot.sphere_centers.max(axis=0) + 10.0
        explorer = Explorer(options, Box(lo, hi), VEHICLE_RADIUS, seed=args.seed)
        rng = np.random.default_rng(args.seed + 1)
        usable = np.flatnonzero(snapshot.sphere_radii >= options.min_planning_radius)
        starts = snapshot.sphere_centers[rng.choice(usable, size=args.iterations)]
        home = snapshot.sphere_centers[usable[0]]
        total: list[float] = []
        stages: dict[str, list[float]] = {}
        home_ms: list[float] = []
        statuses: dict[str, int] = {}
        waypoints: list[int] = []
        candidates: list[int] = []
        explorer.plan(snapshot, starts[0], 0.0, 0.0)  # warm-up (imports, caches)
        for k, start in enumerate(starts):
            fresh = replace(snapshot, version=snapshot.version + k + 1)
            t0 = time.perf_counter()
            plan = explorer.plan(fresh, start, 0.0, float(k))
            total.append((time.perf_counter() - t0) * 1e3)
            for stage, ms in plan.timings_ms.items():
                stages.setdefault(stage, []).append(ms)
            statuses[plan.status.value] = statuses.get(plan.status.value, 0) + 1
            if plan.status is PlanStatus.GOAL:
                explorer.mark_reached(plan.viewpoint)
                waypoints.append(len(plan.path.waypoints))
                candidates.append(plan.candidates)
            t0 = time.perf_counter()
            explorer.plan_home(fresh, start, home)
            home_ms.append((time.perf_counter() - t0) * 1e3)

    result = {
        "spheres": len(snapshot.sphere_radii),
        "edges": len(snapshot.edges),
        "frontiers": len(snapshot.frontiers),
        "obstacle_points": len(snapshot.obstacle_points),
        "iterations": args.iterations,
        "viewpoint_samples": options.viewpoint_samples,
        "blocking_enabled": options.blocking_enabled,
        "iteration_ms": _stats(total),
        "stages_ms": {stage: _stats(v) for stage, v in stages.items()},
        "plan_home_ms": _stats(home_ms),
        "status_counts": statuses,
        "valid_candidates_median": float(np.median(candidates)) if candidates else 0.0,
        "path_waypoints_median": float(np.median(waypoints)) if waypoints else 0.0,
        "blocked_viewpoints": len(explorer.blocked_viewpoints),
    }
    it = result["iteration_ms"]
    print(
        f"planning: {result['spheres']} spheres, {result['edges']} edges, {result['frontiers']} frontiers, "
        f"{args.iterations} iterations"
    )
    print(f"  iteration ms: median {it['median']:.2f}  p95 {it['p95']:.2f}  max {it['max']:.2f}")
    for stage, s in result["stages_ms"].items():
        print(f"  {stage:>8} ms: median {s['median']:.2f}  p95 {s['p95']:.2f}  max {s['max']:.2f}")
    h = result["plan_home_ms"]
    print(f"  plan_home ms: median {h['median']:.2f}  p95 {h['p95']:.2f}  max {h['max']:.2f}")
    print(f"  statuses: {statuses}")
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=2) + "\n")
    return 0
