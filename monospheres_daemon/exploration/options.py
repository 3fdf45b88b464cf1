"""Options of the explorer (Section V of the paper); defaults are the paper's and the reference's."""

from __future__ import annotations

from dataclasses import dataclass

from monospheres_daemon.options import option


@dataclass(frozen=True)
class PlanningCycleOptions:
    """Goal keeping and start-up behaviour of the planning cycle."""

    done_confirmations: int = option(5, lo=1, hi=1000, doc="consecutive DONE answers before exploration is done")
    goal_timeout_base: float = option(20.0, lo=1.0, hi=3600.0, unit="s", doc="a goal is dropped after this ...")
    goal_timeout_per_metre: float = option(2.0, lo=0.0, hi=100.0, unit="s/m", doc="... plus this per metre of path")
    bootstrap_distance: float = option(2.0, lo=0.0, hi=20.0, unit="m",
                                       doc="straight move along the heading while the map is empty")
    rejoin_distance: float = option(3.0, lo=0.0, hi=20.0, unit="m",
                                    doc="outside free space: fly straight to a usable sphere at most this far")



@dataclass(frozen=True)
class ExplorationOptions:
    """Viewpoint sampling, next-best-view selection, blocking and sphere-graph planning."""

    viewpoint_samples: int = option(300, lo=1, hi=100_000, doc="viewpoints sampled per planning iteration")
    min_frontiers_per_viewpoint: int = option(7, lo=1, hi=10_000, doc="frontiers a viewpoint must see")
    frontier_visibility_distance: float = option(10.0, lo=0.5, hi=200.0, unit="m", doc="frontier seen up to this range")
    viewpoint_fov: float = option(2.094395, lo=0.01, hi=6.2832, unit="rad",
                                  doc="horizontal field of view in which a viewpoint sees frontiers")
    viewpoint_vertical_fov: float = option(1.570796, lo=0.01, hi=3.1416, unit="rad",
                                           doc="vertical field of view in which a viewpoint sees frontiers")
    cost_discount: float = option(0.05, lo=0.0, hi=100.0, unit="1/m",
                                  doc="lambda in the NBV score frontiers*exp(-lambda*path_cost)")
    blocking_distance: float = option(7.0, lo=0.0, hi=200.0, unit="m", doc="no viewpoint this close to a visited one")
    blocking_heading: float = option(1.047198, lo=0.0, hi=3.1416, unit="rad",
                                     doc="... with a heading difference below this")
    blocking_enabled: bool = option(True, doc="viewpoint blocking (VPB)")
    local_radius: float = option(15.0, lo=0.5, hi=1000.0, unit="m", doc="local exploration radius tried first")
    path_margin: float = option(0.0, lo=0.0, hi=10.0, unit="m",
                                doc="path shortcuts keep this much more than the vehicle radius from sphere surfaces")
    max_path_slope: float = option(
        0.785398, lo=0.05, hi=1.570796, unit="rad",
        doc="steeper path segments are folded into zigzags (pi/2: off); below the camera's vertical half FoV",
    )
    min_planning_radius: float = option(1.6, lo=0.0, hi=50.0, unit="m", doc="spheres smaller than this are not used")
    clearance_weight: float = option(50.0, lo=0.0, hi=10_000.0, doc="w in the edge cost d*(1 + w*s^2)")
    clearance_radius: float = option(4.0, lo=0.1, hi=100.0, unit="m",
                                     doc="s = max(0, 1 - r/clearance_radius): spheres this large are not penalised")
    viewpoint_margin: float = option(1.0, lo=0.0, hi=10.0, unit="m",
                                     doc="viewpoints keep this much more than the vehicle radius from their "
                                         "sphere's surface (as far as the sphere allows)")
    min_viewpoint_distance: float = option(3.0, lo=0.0, hi=100.0, unit="m",
                                           doc="viewpoints closer than this to the vehicle are not sampled")
    reaching_distance: float = option(1.0, lo=0.05, hi=20.0, unit="m", doc="a viewpoint counts as reached within this")
    replan_rate: float = option(5.0, lo=0.1, hi=100.0, unit="Hz", doc="planning iterations per second")
    cycle: PlanningCycleOptions = option(PlanningCycleOptions(), doc="goal keeping and start-up moves")
