"""The waist of two intersecting spheres, and the balls that carry the vehicle through it."""

from __future__ import annotations

import numpy as np
import pytest

from monospheres_daemon.mapping.sphere_passage import WAIST_MARGIN, passable, waist, waist_balls


def _boundary_of_pair(c_i, r_i, c_j, r_j, samples: int = 20_000) -> np.ndarray:
    """Points of the pair's union boundary: each sphere's surface where the other does not cover it."""
    k = np.arange(samples) + 0.5
    polar, azimuth = np.arccos(1.0 - 2.0 * k / samples), np.pi * (1.0 + 5**0.5) * k
    unit = np.stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)], axis=1)
    on_i, on_j = c_i + r_i * unit, c_j + r_j * unit
    return np.vstack([on_i[np.linalg.norm(on_i - c_j, axis=1) >= r_j], on_j[np.linalg.norm(on_j - c_i, axis=1) >= r_i]])


def test_the_waist_is_the_narrowest_clearance_on_the_line_of_centres() -> None:
    c_i, c_j = np.zeros(3), np.array([3.0, 0.0, 0.0])
    x, a = waist(np.array(3.0), np.array(1.8), np.array(1.8))
    assert x == pytest.approx(1.5) and a == pytest.approx(np.sqrt(1.8**2 - 1.5**2))
    boundary = _boundary_of_pair(c_i, 1.8, c_j, 1.8)
    line = np.linspace(c_i, c_j, 61)
    clearance = np.linalg.norm(line[:, None] - boundary[None], axis=2).min(axis=1)
    assert clearance.min() == pytest.approx(a, abs=0.02)
    assert np.argmin(clearance) == 30  # at the middle
    assert waist(np.array(4.0), np.array(1.8), np.array(1.8))[1] == 0.0  # apart: no waist


def test_passable_pairs_need_overlapping_free_balls_or_a_wide_enough_waist_between_the_centres() -> None:
    vr = 0.8
    d = np.array([2.0, 3.0, 3.4, 4.0])
    r = np.full(4, 1.8)
    # free balls 1.0 + 1.0 overlap at 2 m; at 3 m the waist is 0.99 m, at 3.4 m 0.6 m; at 4 m they are apart
    np.testing.assert_array_equal(passable(d, r, r, vr, waist_margin=0.1), [True, True, False, False])
    np.testing.assert_array_equal(passable(d, r, r, vr, waist_margin=0.2), [True, False, False, False])
    np.testing.assert_array_equal(passable(d, r, r, 0.0, 0.0), [True, True, True, False])  # intersecting
    # a small sphere far inside a large one: no waist between the centres, but the free balls overlap
    assert passable(np.array(0.5), np.array(4.0), np.array(1.7), vr)


@pytest.mark.parametrize(("d", "r_i", "r_j"), [(3.0, 1.8, 1.8), (3.3, 2.4, 1.7), (4.2, 2.2, 2.6)])
def test_waist_balls_lie_in_the_pair_and_chain_the_free_balls_together(d: float, r_i: float, r_j: float) -> None:
    vr = 0.8
    c_i, c_j = np.zeros(3), np.array([d, 0.0, 0.0])
    assert passable(np.array(d), np.array(r_i), np.array(r_j), vr, waist_margin=WAIST_MARGIN * 0.5)
    centres, radii = waist_balls(c_i, r_i, c_j, r_j, vr)
    boundary = _boundary_of_pair(c_i, r_i, c_j, r_j)
    clearance = np.linalg.norm(centres[:, None] - boundary[None], axis=2).min(axis=1)
    np.testing.assert_array_less(radii, clearance + 0.02)  # each ball is inside the union (sampled boundary)
    chain_c = np.vstack([c_i, centres, c_j])
    chain_free = np.concatenate([[r_i], radii, [r_j]]) - vr
    gaps = np.linalg.norm(np.diff(chain_c, axis=0), axis=1) - chain_free[:-1] - chain_free[1:]
    assert (gaps < 0.0).all()  # consecutive free balls overlap from sphere i to sphere j
