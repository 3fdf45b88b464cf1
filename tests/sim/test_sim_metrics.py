import json
import math

import numpy as np

from monospheres_daemon.geometry import Box
from monospheres_daemon.mapping.snapshot import MapSnapshot
from monospheres_daemon.sim.metrics import ExploredArea, RunRecord, explored_area, explored_volume
from monospheres_daemon.sim.world import load_world

BOX = Box(np.array([0.0, 0.0, 0.0]), np.array([10.0, 10.0, 5.0]))


def _snapshot(centers, radii, points=None) -> MapSnapshot:
    points = np.zeros((0, 3)) if points is None else points
    s = MapSnapshot.empty()
    return MapSnapshot(s.stamp, 1, np.asarray(centers, float).reshape(-1, 3), np.asarray(radii, float), s.edges,
                       np.asarray(points, float).reshape(-1, 3), np.zeros(len(points)), s.frontiers)


def test_area_of_one_small_sphere_is_one_column():
    assert explored_area(_snapshot([[1.0, 1.0, 1.0]], [0.5]), BOX) == 2.5 * 2.5


def test_sphere_across_a_column_corner_counts_four_columns():
    # Centre on the corner shared by columns (0,0), (0,1), (1,0), (1,1).
    assert explored_area(_snapshot([[2.5, 2.5, 1.0]], [1.0]), BOX) == 4 * 6.25


def test_sphere_reaching_diagonal_columns_only_through_their_corner():
    # Centre in column (1,1) at its middle; radius 1.3 reaches the 4 side neighbours (1.25 away) but not the
    # diagonal ones (corner distance 1.77).
    assert explored_area(_snapshot([[3.75, 3.75, 1.0]], [1.3]), BOX) == 5 * 6.25


def test_obstacle_points_count_and_outside_points_do_not():
    pts = [[0.1, 0.1, 1.0], [0.2, 0.3, 2.0], [9.9, 9.9, 1.0], [20.0, 1.0, 1.0], [1.0, 1.0, 9.0]]
    assert explored_area(_snapshot(np.zeros((0, 3)), np.zeros(0), pts), BOX) == 2 * 6.25


def test_accumulator_is_incremental_and_clips_partial_columns():
    box = Box(np.array([0.0, 0.0, 0.0]), np.array([6.0, 2.5, 3.0]))  # columns 2.5, 2.5 and a 1.0 m strip
    acc = ExploredArea(box)
    acc.add_points(np.array([[5.5, 1.0, 1.0]]))
    assert acc.area == 1.0 * 2.5
    acc.add_spheres(np.array([[1.0, 1.0, 1.0]]), np.array([0.2]))
    acc.add_snapshot(MapSnapshot.empty())
    assert acc.area == 1.0 * 2.5 + 6.25
    acc.add_points(np.array([[np.nan, 1.0, 1.0]]))
    assert acc.area == 1.0 * 2.5 + 6.25


def test_volume_of_a_sphere_and_of_overlapping_spheres():
    box = Box(np.array([-10.0, -10.0, -10.0]), np.array([10.0, 10.0, 10.0]))
    v = explored_volume(np.array([[0.0, 0.0, 0.0]]), np.array([4.0]), box, resolution=0.25)
    assert abs(v - 4 / 3 * math.pi * 64) / (4 / 3 * math.pi * 64) < 0.02
    twice = explored_volume(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]), np.array([4.0, 4.0]), box, resolution=0.25)
    assert twice == v
    half_out = explored_volume(np.array([[0.0, 0.0, 10.0]]), np.array([4.0]), box, resolution=0.25)
    assert abs(half_out - v / 2) / (v / 2) < 0.03


def test_run_record_collisions_path_and_json():
    world = load_world("small_room")
    rec = RunRecord(world="small_room", vehicle_radius=0.5)
    path = [[-6.0, 0.0, 1.5], [-3.0, 0.0, 1.5], [0.7, 0.0, 1.5], [0.8, 0.0, 1.5], [-3.0, 0.0, 1.5], [0.7, 0.0, 1.5]]
    contacts = [rec.add(float(i), np.array(p), world, area=10.0 * i, energy_wh=0.1 * i) for i, p in enumerate(path)]
    assert contacts == [False, False, True, True, False, True]  # pillar face at x = 1
    assert rec.collisions == 2 and rec.collision_stamps == [2.0, 5.0]
    assert abs(rec.path_length - (3.0 + 3.7 + 0.1 + 3.8 + 3.7)) < 1e-9
    d = json.loads(json.dumps(rec.to_dict()))
    assert d["flight_time_s"] == 5.0 and d["area_m2"] == 50.0 and d["volume_m3"] is None
    assert len(d["series"]["position"]) == len(path)
