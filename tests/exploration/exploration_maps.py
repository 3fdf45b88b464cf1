"""Synthetic map snapshots for the exploration tests (no dependency on the mapping core)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from monospheres_daemon.mapping.snapshot import MapSnapshot


def snapshot_from_spheres(centers, radii, frontiers=None, obstacles=None, version: int = 1) -> MapSnapshot:
    """A snapshot with an edge for every intersecting pair of spheres."""
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    if len(c):
        pairs = cKDTree(c).query_pairs(2.0 * r.max(), output_type="ndarray")
        d = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1) if len(pairs) else np.zeros(0)
        edges = pairs[d < r[pairs[:, 0]] + r[pairs[:, 1]]] if len(pairs) else np.zeros((0, 2), np.int64)
    else:
        edges = np.zeros((0, 2), np.int64)
    f = np.zeros((0, 3)) if frontiers is None else np.asarray(frontiers, dtype=np.float64).reshape(-1, 3)
    o = np.zeros((0, 3)) if obstacles is None else np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
    return MapSnapshot(stamp=0.0, version=version, sphere_centers=c, sphere_radii=r,
                       edges=np.sort(edges, axis=1).astype(np.int64), obstacle_points=o,
                       obstacle_distances=np.ones(len(o)), frontiers=f)


def corridor(length: float, radius: float = 2.5, spacing: float = 2.0, y: float = 0.0, z: float = 0.0):
    """Centres and radii of spheres along the x axis from 0 to ``length``."""
    xs = np.arange(0.0, length + 1e-9, spacing)
    centers = np.column_stack([xs, np.full_like(xs, y), np.full_like(xs, z)])
    return centers, np.full(len(xs), radius)


def polyline_corridor(points, radius: float, spacing: float):
    """Spheres along a polyline through ``points`` ``(K, 3)``."""
    pts = np.asarray(points, dtype=np.float64)
    out = [pts[0]]
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        n = max(int(np.ceil(np.linalg.norm(b - a) / spacing)), 1)
        out.extend(a + (b - a) * t for t in np.linspace(0, 1, n + 1)[1:])
    centers = np.asarray(out)
    return centers, np.full(len(centers), radius)


def frontier_cluster(center, count: int, spread: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    return np.asarray(center, dtype=np.float64) + rng.uniform(-spread, spread, size=(count, 3)) * [1, 1, 0.3]


def max_free_violation(waypoints, centers, radii, vehicle_radius: float, step: float = 0.02) -> float:
    """Largest distance (m) by which a densely sampled point of the polyline leaves every free ball."""
    w = np.asarray(waypoints, dtype=np.float64)
    free = np.asarray(radii) - vehicle_radius
    worst = -np.inf
    for a, b in zip(w[:-1], w[1:], strict=True):
        n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
        pts = a + (b - a) * np.linspace(0, 1, n + 1)[:, None]
        outside = (np.linalg.norm(pts[:, None, :] - centers[None], axis=2) - free[None]).min(axis=1)
        worst = max(worst, float(outside.max()))
    return worst


def min_union_clearance(waypoints, centers, radii, step: float = 0.05, samples: int = 4000) -> float:
    """Smallest distance (m) from a densely sampled point of the polyline to the boundary of the union of
    the balls, by brute force (negative if a point is outside the union).

    The boundary is sampled with ``samples`` Fibonacci points per sphere, kept where no other ball covers
    them; the distance to it overestimates the true one by at most a few centimetres for these radii.
    """
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    k = np.arange(samples) + 0.5
    polar, azimuth = np.arccos(1.0 - 2.0 * k / samples), np.pi * (1.0 + 5**0.5) * k
    unit = np.stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)], axis=1)
    surface = (c[:, None, :] + r[:, None, None] * unit[None]).reshape(-1, 3)
    owner = np.repeat(np.arange(len(c)), samples)
    boundary = np.ones(len(surface), dtype=bool)
    for o in range(len(c)):  # a surface point covered by another ball is not on the union's boundary
        boundary &= (np.linalg.norm(surface - c[o], axis=1) >= r[o] - 1e-9) | (owner == o)
    tree = cKDTree(surface[boundary])
    w = np.asarray(waypoints, dtype=np.float64)
    pts = [w[:1]]
    for a, b in zip(w[:-1], w[1:], strict=True):
        n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
        pts.append(a + (b - a) * np.linspace(0, 1, n + 1)[1:, None])
    p = np.vstack(pts)
    inside = (np.linalg.norm(p[:, None] - c[None], axis=2) < r[None]).any(axis=1)
    dist = tree.query(p)[0]
    return float(np.where(inside, dist, -dist).min())
