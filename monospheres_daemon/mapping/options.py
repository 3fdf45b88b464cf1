"""Options of the sphere map (Section IV of the paper); defaults are the paper's and the reference's."""

from __future__ import annotations

from dataclasses import dataclass

from monospheres_daemon.options import option


@dataclass(frozen=True)
class OvdeOptions:
    """Open-area virtual depth estimation (OVDE)."""

    enabled: bool = option(True, doc="add virtual depth points in open areas")
    grid_cols: int = option(6, lo=1, hi=64, doc="virtual points per image row")
    grid_rows: int = option(6, lo=1, hi=64, doc="virtual points per image column")
    image_fraction: float = option(0.6, lo=0.05, hi=1.0, doc="central fraction of the image the grid spans")
    distance: float = option(15.0, lo=0.5, hi=100.0, unit="m", doc="distance of virtual points from the camera")
    pose_buffer: int = option(10, lo=1, hi=100, doc="earlier poses kept for the visibility and parallax test")
    min_poses_visible: int = option(2, lo=1, hi=100, doc="earlier poses that must also see the virtual point")
    new_pose_distance: float = option(0.3, lo=0.01, hi=10.0, unit="m", doc="translation that adds a buffer pose")
    new_pose_angle: float = option(0.785398, lo=0.01, hi=3.1416, unit="rad", doc="rotation that adds a buffer pose")
    min_parallax: float = option(0.07, lo=0.0, hi=1.5, unit="rad", doc="minimal parallax between two poses")
    min_elevation: float = option(-1.5708, lo=-1.5708, hi=1.5708, unit="rad",
                                  doc="no virtual points on rays below this elevation (-pi/2: off, as in the paper)")
    obstacle_cone_angle: float = option(
        0.15, lo=0.0, hi=1.0, unit="rad", doc="a tracked point within this angle of the ray vetoes the virtual point"
    )
    depth_cap_distance: float = option(
        1.5, lo=0.0, hi=20.0, unit="m",
        doc="a virtual point is no farther along its ray than the nearest known point this close to the ray",
    )
    bearing_noise: float = option(
        1.0, lo=0.0, hi=20.0, unit="px", doc="feature bearing noise for the parallax needed to reach depth std gamma"
    )


@dataclass(frozen=True)
class MappingOptions:
    """Sphere-map parameters."""

    gamma: float = option(
        2.0,
        lo=0.0,
        hi=1000.0,
        unit="m",
        doc="stable-point threshold on VioFrame.quality (position std. or observation distance)",
    )
    max_points_per_frame: int = option(2000, lo=3, hi=1_000_000, doc="larger frames are cut to this many points")
    max_new_point_distance: float = option(
        20.0, lo=0.5, hi=500.0, unit="m", doc="farther tracked points are not inserted as obstacles"
    )
    held_hidden_margin: float = option(
        0.5, lo=0.0, hi=100.0, unit="m",
        doc="a held point this far (or 10 % of the depth, if more) behind the measured points' depth mesh is hidden",
    )  # fmt: skip
    depth_shrink: float = option(
        0.03, lo=0.0, hi=0.5,
        doc="P_f ends this fraction of its depth short of the depth mesh (monocular depth error grows with depth)",
    )  # fmt: skip
    xi: float = option(0.3, lo=0.01, hi=10.0, unit="m", doc="obstacle point resolution (DBOF replacement radius)")
    alpha: float = option(1.1, lo=1.0, hi=10.0, doc="DBOF: delete a point in P_f only if closer than alpha*d_m")
    dbof_enabled: bool = option(True, doc="distance-based obstacle filtering (off: delete every point in P_f)")
    new_spheres_per_update: int = option(150, lo=0, hi=100_000, doc="candidate spheres sampled inside P_f")
    max_sample_distance: float = option(20.0, lo=0.5, hi=500.0, unit="m", doc="candidates at most this far along a ray")
    r_min: float = option(1.6, lo=0.05, hi=50.0, unit="m", doc="smallest sphere radius kept")
    r_max: float = option(10.0, lo=0.1, hi=500.0, unit="m", doc="largest sphere radius")
    vehicle_radius: float = option(0.8, lo=0.0, hi=20.0, unit="m", doc="candidates need more clearance than this")
    redundancy_factor: float = option(
        0.9, lo=0.0, hi=2.0, doc="a sphere is redundant next to a neighbour closer than f*(r_i+r_j)/2"
    )
    frontier_resolution: float = option(1.5, lo=0.05, hi=50.0, unit="m", doc="minimal spacing between frontiers")
    frontier_samples_per_update: int = option(100, lo=0, hi=100_000, doc="points sampled on P_f's surface")
    frontier_band_min: float = option(0.3, lo=0.0, hi=10.0, doc="frontier kept from this x r_min off the spheres")
    frontier_band_max: float = option(1.7, lo=0.0, hi=10.0, doc="... up to this x r_min off the nearest sphere surface")
    frontier_obstacle_clearance: float = option(
        1.5, lo=0.0, hi=50.0, unit="m", doc="frontiers closer than this to an obstacle point are deleted"
    )
    frontier_max_obstacle_distance: float = option(
        10.0, lo=0.1, hi=500.0, unit="m", doc="frontiers farther than this from every obstacle are deleted"
    )
    ovde: OvdeOptions = option(OvdeOptions(), doc="open-area virtual depth")
