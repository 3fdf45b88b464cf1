"""A compact, immutable copy of the sphere map for planning and telemetry."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from monospheres_daemon.geometry import FloatArray


@dataclass(frozen=True)
class MapSnapshot:
    """The map at one update, as plain arrays (world frame, metres).

    Attributes:
        stamp: time of the last frame integrated (s).
        version: increases with every map update; equal versions mean an equal map.
        sphere_centers: ``(S, 3)``.
        sphere_radii: ``(S,)``.
        edges: ``(E, 2)`` int indices into the sphere arrays, one row per pair the vehicle can pass between
            (:func:`sphere_passage.passable`), i < j.
        obstacle_points: ``(M, 3)``.
        obstacle_distances: ``(M,)`` d_m, the smallest distance each point was observed from (m).
        frontiers: ``(F, 3)`` frontier points.
    """

    stamp: float
    version: int
    sphere_centers: FloatArray
    sphere_radii: FloatArray
    edges: np.ndarray
    obstacle_points: FloatArray
    obstacle_distances: FloatArray
    frontiers: FloatArray

    @staticmethod
    def empty() -> MapSnapshot:
        return MapSnapshot(
            stamp=0.0,
            version=0,
            sphere_centers=np.zeros((0, 3)),
            sphere_radii=np.zeros(0),
            edges=np.zeros((0, 2), dtype=np.int64),
            obstacle_points=np.zeros((0, 3)),
            obstacle_distances=np.zeros(0),
            frontiers=np.zeros((0, 3)),
        )
