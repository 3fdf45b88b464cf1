"""Exploration metrics of the paper (Sec. VI-B) and a run record.

Explored area A: the bounding box is divided into 2.5 m x 2.5 m columns; a column counts once any map
sphere overlaps it or an obstacle point lies in it; A is the area of the counted columns (m^2).
Explored volume V: the volume of the union of spheres inside the bounds, estimated on a voxel grid (m^3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from monospheres_daemon.geometry import Box, FloatArray
from monospheres_daemon.mapping.snapshot import MapSnapshot
from monospheres_daemon.sim.world import World


class ExploredArea:
    """Incremental explored-area accumulator over ``bounds`` split into ``cell`` x ``cell`` columns."""

    def __init__(self, bounds: Box, cell: float = 2.5) -> None:
        if not cell > 0.0:
            raise ValueError(f"column size must be positive, got {cell!r}")
        self.bounds = bounds
        self.cell = float(cell)
        self.shape = tuple(int(n) for n in np.ceil(bounds.size[:2] / cell - 1e-9).astype(int))
        self.counted = np.zeros(self.shape, dtype=bool)

    @property
    def area(self) -> float:
        """Area of the counted columns (m^2), clipped at the bounds."""
        lo, hi = self.bounds.lo[:2], self.bounds.hi[:2]
        edges_x = lo[0] + self.cell * np.arange(self.shape[0] + 1)
        edges_y = lo[1] + self.cell * np.arange(self.shape[1] + 1)
        wx = np.minimum(edges_x[1:], hi[0]) - edges_x[:-1]
        wy = np.minimum(edges_y[1:], hi[1]) - edges_y[:-1]
        return float((self.counted * np.outer(wx, wy)).sum())

    def add_points(self, points: FloatArray) -> None:
        """Count the columns holding ``(N, 3)`` points inside the bounds."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        p = p[np.isfinite(p).all(axis=1)]
        p = p[self.bounds.contains(p)]
        if len(p) == 0:
            return
        ij = np.minimum(((p[:, :2] - self.bounds.lo[:2]) // self.cell).astype(int), np.array(self.shape) - 1)
        self.counted[ij[:, 0], ij[:, 1]] = True

    def add_spheres(self, centers: FloatArray, radii: FloatArray) -> None:
        """Count the columns that spheres overlap (horizontally, for spheres reaching into the box's heights)."""
        c = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
        r = np.asarray(radii, dtype=np.float64).reshape(-1)
        ok = np.isfinite(c).all(axis=1) & np.isfinite(r) & (r > 0)
        ok &= (c[:, 2] - r <= self.bounds.hi[2]) & (c[:, 2] + r >= self.bounds.lo[2])
        c, r = c[ok], r[ok]
        if len(c) == 0:
            return
        lo = self.bounds.lo[:2]
        span = int(math.ceil(2 * r.max() / self.cell)) + 2
        first = np.floor((c[:, :2] - r[:, None] - lo) / self.cell).astype(int)
        off = np.arange(span)
        ix = first[:, 0, None, None] + off[None, :, None]  # (S, span, 1)
        iy = first[:, 1, None, None] + off[None, None, :]  # (S, 1, span)
        # Distance from each centre to the nearest point of each candidate column rectangle.
        x0, y0 = lo[0] + ix * self.cell, lo[1] + iy * self.cell
        dx = np.maximum(np.maximum(x0 - c[:, 0, None, None], c[:, 0, None, None] - (x0 + self.cell)), 0.0)
        dy = np.maximum(np.maximum(y0 - c[:, 1, None, None], c[:, 1, None, None] - (y0 + self.cell)), 0.0)
        hit = (dx * dx + dy * dy < (r * r)[:, None, None])
        hit &= (ix >= 0) & (ix < self.shape[0]) & (iy >= 0) & (iy < self.shape[1])
        s, a, b = np.nonzero(hit)
        self.counted[ix[s, a, 0], iy[s, 0, b]] = True

    def add_snapshot(self, snapshot: MapSnapshot) -> None:
        """Count everything in a map snapshot (spheres and obstacle points)."""
        self.add_spheres(snapshot.sphere_centers, snapshot.sphere_radii)
        self.add_points(snapshot.obstacle_points)


def explored_area(snapshot: MapSnapshot, bounds: Box, cell: float = 2.5) -> float:
    """Explored area A (m^2) of one map snapshot."""
    acc = ExploredArea(bounds, cell)
    acc.add_snapshot(snapshot)
    return acc.area


def explored_volume(centers: FloatArray, radii: FloatArray, bounds: Box, resolution: float = 1.0) -> float:
    """Volume (m^3) of the union of spheres inside ``bounds``, counted on voxel centres ``resolution`` apart."""
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    ok = np.isfinite(c).all(axis=1) & np.isfinite(r) & (r > 0)
    c, r = c[ok], r[ok]
    shape = np.ceil(bounds.size / resolution - 1e-9).astype(int)
    occupied = np.zeros(shape, dtype=bool)
    axes = [bounds.lo[k] + resolution * (np.arange(shape[k]) + 0.5) for k in range(3)]
    for ci, ri in zip(c, r, strict=True):
        lo_i = np.maximum(np.floor((ci - ri - bounds.lo) / resolution).astype(int), 0)
        hi_i = np.minimum(np.ceil((ci + ri - bounds.lo) / resolution).astype(int) + 1, shape)
        if (hi_i <= lo_i).any():
            continue
        dx = (axes[0][lo_i[0] : hi_i[0]] - ci[0]) ** 2
        dy = (axes[1][lo_i[1] : hi_i[1]] - ci[1]) ** 2
        dz = (axes[2][lo_i[2] : hi_i[2]] - ci[2]) ** 2
        inside = dx[:, None, None] + dy[None, :, None] + dz[None, None, :] <= ri * ri
        occupied[lo_i[0] : hi_i[0], lo_i[1] : hi_i[1], lo_i[2] : hi_i[2]] |= inside
    return float(occupied.sum()) * resolution**3


@dataclass
class RunRecord:
    """The time series of one simulated flight and its totals (JSON-ready via :meth:`to_dict`).

    ``add`` takes the true vehicle position at ``stamp`` (s); the path length, flight time and the
    collision count follow from consecutive samples (a collision counts once per contact episode).
    """

    world: str
    vehicle_radius: float
    stamps: list[float] = field(default_factory=list)
    positions: list[list[float]] = field(default_factory=list)
    areas: list[float] = field(default_factory=list)
    volumes: list[float] = field(default_factory=list)
    battery_remaining: list[float] = field(default_factory=list)
    energy_wh: list[float] = field(default_factory=list)
    path_length: float = 0.0
    collisions: int = 0
    collision_stamps: list[float] = field(default_factory=list)
    _in_contact: bool = False

    def add(
        self,
        stamp: float,
        position: FloatArray,
        world: World,
        area: float = math.nan,
        volume: float = math.nan,
        battery_remaining: float = math.nan,
        energy_wh: float = math.nan,
    ) -> bool:
        """Record one sample; returns whether the vehicle is in collision with the ground truth."""
        p = np.asarray(position, dtype=np.float64).reshape(3)
        if self.positions and np.isfinite(p).all():
            self.path_length += float(np.linalg.norm(p - np.asarray(self.positions[-1])))
        contact = bool(np.isfinite(p).all()) and world.collides(p, self.vehicle_radius)
        if contact and not self._in_contact:
            self.collisions += 1
            self.collision_stamps.append(float(stamp))
        self._in_contact = contact
        self.stamps.append(float(stamp))
        self.positions.append([float(x) for x in p])
        self.areas.append(float(area))
        self.volumes.append(float(volume))
        self.battery_remaining.append(float(battery_remaining))
        self.energy_wh.append(float(energy_wh))
        return contact

    @property
    def flight_time(self) -> float:
        return self.stamps[-1] - self.stamps[0] if self.stamps else 0.0

    def to_dict(self) -> dict[str, Any]:
        """Totals and the time series as plain JSON-serialisable data (NaN becomes None)."""

        def clean(xs: list[float]) -> list[float | None]:
            return [x if math.isfinite(x) else None for x in xs]

        last = {
            "area_m2": next((a for a in reversed(self.areas) if math.isfinite(a)), None),
            "volume_m3": next((v for v in reversed(self.volumes) if math.isfinite(v)), None),
            "energy_wh": next((e for e in reversed(self.energy_wh) if math.isfinite(e)), None),
        }
        return {
            "world": self.world,
            "vehicle_radius": self.vehicle_radius,
            "flight_time_s": self.flight_time,
            "path_length_m": self.path_length,
            "collisions": self.collisions,
            "collision_stamps": self.collision_stamps,
            **last,
            "series": {
                "stamp": self.stamps,
                "position": self.positions,
                "area_m2": clean(self.areas),
                "volume_m3": clean(self.volumes),
                "battery_remaining": clean(self.battery_remaining),
                "energy_wh": clean(self.energy_wh),
            },
        }
