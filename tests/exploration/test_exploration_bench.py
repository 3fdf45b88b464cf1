import argparse
import json

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from monospheres_daemon.bench import planning


def test_maze_is_deterministic_connected_and_sized():
    a = planning.maze_snapshot(600, seed=4)
    b = planning.maze_snapshot(600, seed=4)
    assert len(a.sphere_radii) == 600
    np.testing.assert_array_equal(a.sphere_centers, b.sphere_centers)
    np.testing.assert_array_equal(a.edges, b.edges)
    n = len(a.sphere_radii)
    graph = coo_matrix((np.ones(len(a.edges)), (a.edges[:, 0], a.edges[:, 1])), shape=(n, n))
    assert connected_components(graph, directed=False)[0] == 1
    assert len(a.frontiers) > 0


def test_bench_writes_its_numbers(tmp_path):
    parser = argparse.ArgumentParser()
    planning.add_arguments(parser)
    out = tmp_path / "planning.json"
    args = parser.parse_args(["--spheres", "400", "--iterations", "5", "--out", str(out)])
    assert planning.run(args) == 0
    result = json.loads(out.read_text())
    assert result["spheres"] == 400 and result["iterations"] == 5
    assert set(result["iteration_ms"]) == {"median", "p95", "max"}
    assert sum(result["status_counts"].values()) == 5
