"""Whether, and where, a vehicle can pass between two intersecting free-space spheres.

The vehicle's centre must stay ``vehicle_radius`` from the boundary of the union of the spheres. Two
spheres whose balls shrunk by the vehicle's radius overlap can obviously be passed between; so can many
that do not, through the *waist* of the pair: the circle where their surfaces meet, of radius ``a``
around a point on the line of centres. A point on the line of centres between the two centres is
``sqrt(a^2 + (x - t)^2)`` from the union's boundary (its nearest boundary point is on that circle;
``t`` and ``x`` are its and the circle's distances from the first centre), so the whole line of centres
keeps at least ``a`` from it, and a ball of that radius around any such point lies inside the pair.
Other spheres can only add free space, so this is safe in any map.

Requiring the shrunk balls to overlap cut a cave's sphere graph into dozens of parts while the
spheres themselves still overlapped widely (after points arrive the radii shrink); the waist keeps
these connected.

World frame, metres. Pure.
"""

from __future__ import annotations

import numpy as np

from monospheres_daemon.geometry import BoolArray, FloatArray

#: A waist must clear the vehicle's radius by this much (m) to count as a passage.
WAIST_MARGIN = 0.2


def waist(d: FloatArray, r_i: FloatArray, r_j: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(x, a)`` of spheres with radii ``r_i``, ``r_j`` whose centres are ``d`` apart (arrays of one shape):
    the distance of the circle where the surfaces meet from the first centre along the line of centres,
    and its radius (0 where the spheres do not intersect)."""
    d = np.maximum(np.asarray(d, dtype=np.float64), 1e-12)
    x = (d**2 + r_i**2 - r_j**2) / (2.0 * d)
    a = np.sqrt(np.maximum(r_i**2 - x**2, 0.0))
    return x, np.where(d < r_i + r_j, a, 0.0)


def passable(d: FloatArray, r_i: FloatArray, r_j: FloatArray, vehicle_radius: float,
             waist_margin: float = WAIST_MARGIN) -> BoolArray:
    """Whether the vehicle's centre can go between the two centres of each pair inside the pair's union:
    their balls shrunk by ``vehicle_radius`` overlap, or their waist lies between the centres and is at
    least ``vehicle_radius + waist_margin`` wide. With both zero: whether the spheres intersect."""
    d = np.asarray(d, dtype=np.float64)
    x, a = waist(d, r_i, r_j)
    through_waist = (x > 0.0) & (x < d) & (a >= vehicle_radius + waist_margin) & (d < r_i + r_j)
    return (d < r_i + r_j - 2.0 * vehicle_radius) | through_waist


def waist_balls(c_i: FloatArray, r_i: float, c_j: FloatArray, r_j: float, vehicle_radius: float
                ) -> tuple[FloatArray, FloatArray]:
    """``(centres (K, 3), radii (K,))`` of balls on the line of centres that lie inside the pair's union and
    whose balls shrunk by ``vehicle_radius`` overlap in a chain from sphere i's shrunk ball to sphere j's.

    For a pair that is :func:`passable` through its waist but whose shrunk balls do not overlap. Each ball
    is centred at a point of the line of centres with its distance to the union's boundary as radius.
    """
    c_i, c_j = np.asarray(c_i, dtype=np.float64), np.asarray(c_j, dtype=np.float64)
    d = float(np.linalg.norm(c_j - c_i))
    x, a = (float(v) for v in waist(np.array(d), np.array(r_i), np.array(r_j)))
    start, end = r_i - vehicle_radius, d - (r_j - vehicle_radius)  # where the shrunk balls end on the line
    narrowest = a - vehicle_radius
    # consecutive shrunk balls overlap when their centres are less than twice the narrowest apart
    n = max(int(np.ceil((end - start) / (1.9 * narrowest))), 1)
    t = np.linspace(start, end, n + 1)
    radii = np.sqrt(a**2 + (x - t) ** 2)
    return c_i + np.outer(t / d, c_j - c_i), radii
