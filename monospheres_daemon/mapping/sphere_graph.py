"""The free-space spheres S and the graph G of intersecting spheres (Sections IV-D and IV-E of the paper).

Sphere centres are fixed once added; radii change. The graph has an edge for every pair of spheres the
vehicle can pass between (:func:`sphere_passage.passable` with the vehicle's radius): the paper's
"intersecting spheres", narrowed to those pairs, which are the ones the planner can use. With a
vehicle radius of 0 these are all intersecting pairs. The graph is updated only around the spheres
touched in an update. Redundant spheres are removed as in SphereMap (Musil et al. 2022), without
disconnecting the graph, so pruning never cuts a passage the planner needs.
"""

from __future__ import annotations

import itertools

import numpy as np

from monospheres_daemon.geometry import FloatArray
from monospheres_daemon.mapping.point_index import IntArray, PointIndex
from monospheres_daemon.mapping.sphere_passage import passable


class SphereGraph:
    """Spheres in stable slots (world frame, m) and the graph of the pairs a vehicle of ``vehicle_radius``
    (m) can pass between, with waists ``waist_margin`` (m) wider than it (:func:`sphere_passage.passable`)."""

    def __init__(self, vehicle_radius: float = 0.0, waist_margin: float = 0.0) -> None:
        self.vehicle_radius = float(vehicle_radius)
        self.waist_margin = float(waist_margin)
        self.index = PointIndex()
        self._radii = np.zeros(1024)
        self._adjacency: dict[int, set[int]] = {}
        self._n_edges = 0
        self._slot_edges: IntArray | None = None  # (E, 2) slot pairs a < b, rebuilt after an edge change

    def __len__(self) -> int:
        return len(self.index)

    @property
    def n_edges(self) -> int:
        return self._n_edges

    def centres(self, slots: IntArray) -> FloatArray:
        return self.index.positions[slots]

    def radii(self, slots: IntArray) -> FloatArray:
        return self._radii[slots]

    def neighbours(self, slot: int) -> set[int]:
        return self._adjacency.get(int(slot), set())

    def max_radius(self) -> float:
        alive = self.index.alive_ids()
        return float(self._radii[alive].max()) if len(alive) else 0.0

    def in_box(self, lo: FloatArray, hi: FloatArray) -> IntArray:
        """Slots of spheres whose centres lie inside the axis-aligned box ``[lo, hi]``."""
        centre = 0.5 * (lo + hi)
        _, slots = self.index.query_ball(centre[None, :], float(np.linalg.norm(hi - lo)) / 2 + 1e-9)
        c = self.index.positions[slots]
        return slots[((c >= lo) & (c <= hi)).all(axis=1)]

    def add(self, centres: FloatArray, radii: FloatArray) -> IntArray:
        slots = self.index.add(centres)
        if len(slots) and slots[-1] >= len(self._radii):
            self._radii = np.resize(self._radii, max(slots[-1] + 1, 2 * len(self._radii)))
        self._radii[slots] = radii
        for s in slots.tolist():
            self._adjacency[s] = set()
        return slots

    def set_radii(self, slots: IntArray, radii: FloatArray) -> None:
        self._radii[slots] = radii

    def remove(self, slots: IntArray) -> None:
        for s in np.asarray(slots, dtype=np.int64).tolist():
            nbrs = self._adjacency.pop(s, set())
            self._n_edges -= len(nbrs)
            if nbrs:
                self._slot_edges = None
            for n in nbrs:
                self._adjacency[n].discard(s)
        self.index.remove(slots)

    def distance_to_surfaces(self, points: FloatArray, search: float) -> FloatArray:
        """Per point, ``min_j |p - c_j| - r_j`` over spheres with centres within ``search`` (m); ``inf`` if none.

        Negative values mean the point is inside a sphere.
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.full(len(p), np.inf)
        q, s, d = self.index.query_ball_distances(p, search)
        if len(q):
            np.minimum.at(out, q, d - self._radii[s])
        return out

    def redundant_next_to_existing(self, centres: FloatArray, radii: FloatArray, factor: float) -> np.ndarray:
        """For new spheres: whether an existing sphere at least as large is closer than ``factor * (r_i + r_j) / 2``.

        Such a sphere would be deleted as redundant right after being added, so it need not be added.
        """
        c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
        r = np.asarray(radii, dtype=np.float64).reshape(-1)
        out = np.zeros(len(c), dtype=bool)
        if len(c) == 0 or len(self) == 0:
            return out
        q, s, dist = self.index.query_ball_distances(c, factor * (r + self.max_radius()) / 2)
        hit = (self._radii[s] >= r[q]) & (dist < factor * (r[q] + self._radii[s]) / 2)
        out[q[hit]] = True
        return out

    def update_edges(self, touched: IntArray) -> None:
        """Recompute the edges of ``touched`` spheres: an edge iff the vehicle can pass between the pair."""
        touched = np.unique(np.asarray(touched, dtype=np.int64))
        touched = touched[self.index.alive[touched]]
        if len(touched) == 0:
            return
        c, r = self.index.positions[touched], self._radii[touched]
        q, s, dist = self.index.query_ball_distances(c, r + self.max_radius())
        ok = (s != touched[q]) & passable(dist, r[q], self._radii[s], self.vehicle_radius, self.waist_margin)
        q, s = q[ok], s[ok]
        order = np.argsort(q, kind="stable")
        q, s = q[order], s[order]
        bounds = np.searchsorted(q, np.arange(len(touched) + 1))
        for k, slot in enumerate(touched.tolist()):
            new = set(s[bounds[k] : bounds[k + 1]].tolist())
            old = self._adjacency[slot]
            gone, came = old - new, new - old
            for n in gone:
                self._adjacency[n].discard(slot)
            for n in came:
                self._adjacency[n].add(slot)
            self._adjacency[slot] = new
            self._n_edges += len(came) - len(gone)
            if came or gone:
                self._slot_edges = None

    def _stays_connected_without(self, slot: int, via: int | None = None) -> bool:
        """Whether the neighbours of ``slot`` stay connected through their own neighbours once it is gone.

        True at once if neighbour ``via`` is adjacent to all the others. Otherwise only paths within two
        hops of ``slot`` are searched, so this may refuse a deletion that a longer
        path would allow, but it never disconnects the graph.
        """
        nbrs = self._adjacency[slot]
        if len(nbrs) <= 1 or (via is not None and nbrs - {via} <= self._adjacency[via]):
            return True
        allowed = set(nbrs)
        for n in nbrs:
            allowed |= self._adjacency[n]
        allowed.discard(slot)
        start = next(iter(nbrs))
        seen = {start}
        stack = [start]
        while stack:
            for m in self._adjacency[stack.pop()]:
                if m in allowed and m not in seen:
                    seen.add(m)
                    stack.append(m)
        return nbrs <= seen

    def prune_redundant(self, touched: IntArray, factor: float) -> int:
        """Delete touched spheres that a neighbour at least as large makes redundant; smallest first.

        Sphere i is redundant if a neighbour j with ``r_j >= r_i`` has ``|c_i - c_j| < factor * (r_i + r_j) / 2``
        and deleting i keeps its neighbours connected. Returns the number deleted.
        """
        touched = np.unique(np.asarray(touched, dtype=np.int64))
        touched = touched[self.index.alive[touched]]
        if len(touched) == 0:
            return 0
        pos, rad = self.index.positions, self._radii
        deleted = 0
        for slot in touched[np.argsort(rad[touched], kind="stable")].tolist():
            nbrs = self._adjacency.get(slot)
            if not nbrs:
                continue
            nb = np.fromiter(nbrs, dtype=np.int64, count=len(nbrs))
            dist = np.linalg.norm(pos[nb] - pos[slot], axis=1)
            close = (rad[nb] >= rad[slot]) & (dist < factor * (rad[nb] + rad[slot]) / 2)
            if close.any() and self._stays_connected_without(slot, int(nb[np.argmax(close)])):
                self.remove(np.array([slot]))
                deleted += 1
        return deleted

    def arrays(self) -> tuple[FloatArray, FloatArray, IntArray]:
        """Copies of the alive centres ``(S, 3)``, radii ``(S,)`` and edges ``(E, 2)`` (i < j, compact indices)."""
        ids = self.index.alive_ids()
        lookup = np.full(self.index.size, -1, dtype=np.int64)
        lookup[ids] = np.arange(len(ids))
        if self._slot_edges is None:
            adjacency = self._adjacency
            counts = np.fromiter(map(len, adjacency.values()), dtype=np.int64, count=len(adjacency))
            a = np.repeat(np.fromiter(adjacency.keys(), dtype=np.int64, count=len(adjacency)), counts)
            b = np.fromiter(itertools.chain.from_iterable(adjacency.values()), dtype=np.int64, count=int(counts.sum()))
            self._slot_edges = np.stack([a, b], axis=1)[a < b]
        e = lookup[self._slot_edges] if len(self._slot_edges) else self._slot_edges.copy()
        e = np.sort(e, axis=1)
        e = e[np.lexsort((e[:, 1], e[:, 0]))] if len(e) else e
        return self.index.positions[ids].copy(), self._radii[ids].copy(), e

    def restore(self, centres: FloatArray, radii: FloatArray, edges: IntArray) -> None:
        """Load spheres and edges as they are (e.g. from a saved map); indices of ``edges`` refer to the rows."""
        slots = self.add(np.asarray(centres, dtype=np.float64).reshape(-1, 3), np.asarray(radii, dtype=np.float64))
        for a, b in np.asarray(edges, dtype=np.int64).reshape(-1, 2).tolist():
            self._adjacency[int(slots[a])].add(int(slots[b]))
            self._adjacency[int(slots[b])].add(int(slots[a]))
        self._n_edges = sum(len(n) for n in self._adjacency.values()) // 2
        self._slot_edges = None
