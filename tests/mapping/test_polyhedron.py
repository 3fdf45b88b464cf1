"""P_f inside test and signed distance against brute-force references on random meshes."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from mapping_frames import PINHOLE

from monospheres_daemon.geometry import RigidTransform
from monospheres_daemon.mapping.depth_mesh import build_depth_mesh
from monospheres_daemon.mapping.polyhedron import FreeSpacePolyhedron


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(ab @ ab, 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _triangle_distance_reference(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Plane distance where the projection falls inside the triangle, else the nearest edge."""
    n = np.cross(b - a, c - a)
    n = n / np.linalg.norm(n)
    h = (p - a) @ n
    proj = p - h[:, None] * n
    inside = np.ones(len(p), dtype=bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= (np.cross(v - u, proj - u) @ n) >= 0
    edges = np.min([segment_distance(p, a, b), segment_distance(p, b, c), segment_distance(p, c, a)], axis=0)
    return np.where(inside, np.abs(h), edges)


def _ray_hits_reference(p: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Whether the segment camera (origin) -> p ends before the ray meets any mesh triangle (Moller-Trumbore)."""
    rng = np.linalg.norm(p, axis=1)
    d = p / rng[:, None]
    inside = np.zeros(len(p), dtype=bool)
    for a, b, c in tris:
        e1, e2 = b - a, c - a
        h = np.cross(d, e2)
        det = h @ e1
        f = 1.0 / det
        s = -a
        u = f * (h @ s)
        q = np.cross(s, e1)
        v = f * (d @ q)
        t = f * (e2 @ q)
        hit = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        inside |= hit & (rng < t)
    return inside


@st.composite
def meshes(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, int]:
    seed = draw(st.integers(0, 2**31 - 1))
    n = draw(st.integers(3, 40))
    return np.random.default_rng(seed).random((n, 3)), np.random.default_rng(seed + 1).random((200, 3)), seed


@settings(max_examples=40, deadline=None)
@given(meshes())
def test_inside_and_signed_distance_match_brute_force(data: tuple[np.ndarray, np.ndarray, int]) -> None:
    unit, qunit, seed = data
    uv = unit[:, :2] * [PINHOLE.width - 1, PINHOLE.height - 1]
    depth = 1.0 + 19.0 * unit[:, 2]
    rays = PINHOLE.unproject(uv)
    pts = rays * depth[:, None]
    mesh = build_depth_mesh(pts, PINHOLE)
    if mesh is None:
        return
    yaw = seed % 7
    pose = RigidTransform(
        np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1.0]]), [1.0, -2.0, 3.0]
    )
    poly = FreeSpacePolyhedron(mesh, pose, PINHOLE)
    q_cam = (qunit - 0.5) * [30.0, 22.0, 50.0] + [0.0, 0.0, 12.0]
    q_world = pose.apply(q_cam)

    tris = pts[mesh.triangles]
    inside_ref = _ray_hits_reference(q_cam, tris)
    side = np.stack(
        [np.zeros((len(mesh.boundary_edges), 3)), pts[mesh.boundary_edges[:, 0]], pts[mesh.boundary_edges[:, 1]]],
        axis=1,
    )
    surface = np.concatenate([tris, side])
    dist_ref = np.min([_triangle_distance_reference(q_cam, a, b, c) for a, b, c in surface], axis=0)
    clear = dist_ref > 1e-6  # skip points on the surface, where inside/outside is a matter of rounding

    np.testing.assert_array_equal(poly.contains(q_world)[clear], inside_ref[clear])
    sd = poly.signed_distance(q_world)
    np.testing.assert_allclose(np.abs(sd), dist_ref, atol=1e-7)
    np.testing.assert_array_equal((sd > 0)[clear], inside_ref[clear])
    capped = poly.signed_distance(q_world, cap=2.0)
    np.testing.assert_allclose(capped, np.clip(sd, -2.0, 2.0), atol=1e-7)
    # Per-point caps clip exactly; below a per-point floor the result only has to stay below that floor.
    rng = np.random.default_rng(seed)
    cap = rng.uniform(0.0, 3.0, len(q_world))
    floor = rng.uniform(0.0, 3.0, len(q_world))
    ud = poly.unsigned_distance(q_world, cap=cap, floor=floor)
    exact = np.minimum(dist_ref, cap)
    above = exact > floor + 1e-7
    np.testing.assert_allclose(ud[above], exact[above], atol=1e-7)
    assert (ud[~above] <= np.maximum(floor[~above], exact[~above]) + 1e-7).all()
    assert (ud >= exact - 1e-7).all()


def test_samples_lie_inside_and_on_the_surface() -> None:
    rng = np.random.default_rng(3)
    uv = rng.random((30, 2)) * [PINHOLE.width - 1, PINHOLE.height - 1]
    pts = PINHOLE.unproject(uv) * rng.uniform(3, 15, size=(30, 1))
    mesh = build_depth_mesh(pts, PINHOLE)
    assert mesh is not None
    poly = FreeSpacePolyhedron(mesh, RigidTransform.identity(), PINHOLE)
    interior = poly.sample_interior(rng, 200, max_distance=8.0)
    assert len(interior) > 100
    assert poly.contains(interior).all()
    assert (np.linalg.norm(interior, axis=1) <= 8.0 + 1e-9).all()
    surface = poly.sample_surface(rng, 200)
    assert np.allclose(poly.unsigned_distance(surface), 0.0, atol=1e-7)


def test_degenerate_inputs_give_no_mesh() -> None:
    assert build_depth_mesh(np.array([[0, 0, 5.0], [1, 0, 5.0]]), PINHOLE) is None
    collinear = np.array([[x, 0.0, 5.0] for x in (-1.0, 0.0, 1.0, 2.0)])
    assert build_depth_mesh(collinear, PINHOLE) is None
    dup = np.array([[0, 0, 5.0]] * 5)
    assert build_depth_mesh(dup, PINHOLE) is None
