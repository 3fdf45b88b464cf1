"""What one sphere-map update did: counts, per-stage timings and map sizes."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class UpdateCounts:
    """Per-update counters. Every dropped input point is counted in exactly one ``dropped_*`` field."""

    input_points: int = 0
    dropped_nonfinite: int = 0
    dropped_behind_camera: int = 0
    dropped_outside_image: int = 0
    dropped_unstable: int = 0
    dropped_too_far: int = 0
    truncated: int = 0
    held_points: int = 0
    held_hidden: int = 0
    mesh_points: int = 0
    degenerate_triangulation: int = 0
    virtual_points_used: int = 0
    spheres_added: int = 0
    spheres_deleted: int = 0
    spheres_redundant: int = 0
    obstacle_points_added: int = 0
    obstacle_points_deleted: int = 0
    obstacle_points_protected: int = 0
    frontiers_added: int = 0
    frontiers_deleted: int = 0


@dataclass
class UpdateReport:
    """Result of :meth:`SphereMap.update`.

    Attributes:
        stamp: the frame's stamp (s).
        skipped: the whole frame was rejected (``reason`` says why); the map is unchanged.
        timings_ms: stage name -> wall time of that stage (ms), from the map's injected clock.
        counts: see :class:`UpdateCounts`.
        spheres, edges, obstacle_points, frontiers: map sizes after the update.
    """

    stamp: float
    skipped: bool = False
    reason: str = ""
    timings_ms: dict[str, float] = field(default_factory=dict)
    counts: UpdateCounts = field(default_factory=UpdateCounts)
    spheres: int = 0
    edges: int = 0
    obstacle_points: int = 0
    frontiers: int = 0

    @property
    def total_ms(self) -> float:
        return float(sum(self.timings_ms.values()))
