import argparse
import json
import math

import numpy as np

from monospheres_daemon.bench import viewpoint_clearance as bench
from monospheres_daemon.exploration.options import ExplorationOptions
from monospheres_daemon.geometry import Box, RigidTransform
from monospheres_daemon.sim import primitives
from monospheres_daemon.sim.world import build_world
from tests.exploration.exploration_maps import frontier_cluster, snapshot_from_spheres

VR = 0.8
#: A wall whose face is the plane x = 5 m, over a ground plane.
WALL = build_world("wall", [primitives.Ground(size=(40.0, 40.0)),
                            primitives.Box(base=(7.0, 0.0, 0.0), size=(4.0, 20.0, 10.0))],
                   Box(np.array([-20.0, -20.0, 0.0]), np.array([20.0, 20.0, 10.0])), np.array([0.0, 0.0, 3.0]), 0.0)


def _map_reaching_into_the_wall():
    """Spheres along x at 3 m height; the last (x = 3.8, r = 2.2) reaches 1.0 m into the wall."""
    centers = np.array([[0.0, 0.0, 3.0], [1.5, 0.0, 3.0], [3.8, 0.0, 3.0]])
    radii = np.array([2.0, 2.0, 2.2])
    frontiers = frontier_cluster([4.0, 0.0, 3.0], 40, 2.0, seed=3)
    return snapshot_from_spheres(centers, radii, frontiers)


def test_a_margin_as_deep_as_the_sphere_reaches_into_the_wall_keeps_viewpoints_out_of_contact():
    snap = _map_reaching_into_the_wall()
    args = (snap, WALL, RigidTransform.identity(), np.array([0.0, 0.0, 3.0]), ExplorationOptions(), VR)
    flush = bench.viewpoint_clearance(*args, margin=0.0, samples=4000)
    deep = bench.viewpoint_clearance(*args, margin=1.0, samples=4000)
    assert flush.valid > 100 and deep.valid > 100
    assert flush.in_contact > 0.01 and flush.min_m < VR  # the flush ball reaches 1.0 m into the wall
    assert deep.in_contact == 0.0 and deep.min_m >= VR - 1e-9
    assert flush.near[0] >= flush.in_contact and flush.near[1] >= flush.near[0]


def test_clearance_is_measured_in_the_true_frame():
    snap = _map_reaching_into_the_wall()
    drift = RigidTransform.from_yaw(0.0, np.array([-1.0, 0.0, 0.0]))  # the estimate sees everything 1 m short
    moved = bench.viewpoint_clearance(snap, WALL, drift, np.array([0.0, 0.0, 3.0]), ExplorationOptions(), VR,
                                      margin=1.0, samples=4000)
    assert moved.in_contact > 0.2  # in truth the map lies 1 m nearer the wall


def test_no_frontiers_gives_no_viewpoints():
    snap = snapshot_from_spheres(np.array([[0.0, 0.0, 3.0]]), np.array([2.0]))
    r = bench.viewpoint_clearance(snap, WALL, RigidTransform.identity(), np.array([0.0, 0.0, 3.0]),
                                  ExplorationOptions(), VR, margin=1.0, samples=100)
    assert r.valid == 0 and math.isnan(r.min_m)


def test_bench_writes_its_numbers(tmp_path):
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    out = tmp_path / "clearance.json"
    args = parser.parse_args(["--world", "small_room", "--time", "15", "--samples", "2000", "--margins", "0", "1",
                              "--out", str(out)])
    assert bench.run(args) == 0
    result = json.loads(out.read_text())
    assert result["world"] == "small_room" and result["sim_seconds"] > 0 and result["spheres"] > 0
    assert [m["margin"] for m in result["margins"]] == [0.0, 1.0]
    for m in result["margins"]:
        assert 0.0 <= m["in_contact"] <= 1.0 and len(m["near"]) == len(bench.NEAR)
