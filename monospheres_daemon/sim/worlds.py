"""Seeded procedural worlds modelled on the paper's simulation worlds (Sec. VI-B).

``generate_world_spec(kind, seed)`` returns a world-file mapping (the same schema as
``config/worlds/*.yaml``); the same kind and seed always give the same world. The shipped
``earthquake``, ``cave``, ``rooftops`` and ``sparse`` files are these generators at seed 0.

- ``earthquake``: collapsed (tilted) houses and rubble, a bus with a textureless roof, thin smooth
  metal rods, and a starting valley between two rows of houses. 140 x 140 m.
- ``cave``: large branching tunnels (radius 3-4.5 m) in rock. 80 x 80 m.
- ``rooftops``: blocks of buildings that must be flown over through open space, textured roofs. 70 x 70 m.
- ``sparse``: an open field with scattered trees. 80 x 80 m.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from monospheres_daemon.sim.primitives import segment_distance
from monospheres_daemon.sim.world import World, world_from_spec

Spec = dict[str, Any]


def _r(x: float) -> float:
    return round(float(x), 2)


def _v(*xs: float) -> list[float]:
    return [_r(x) for x in xs]


def _far_from(p: np.ndarray, placed: list[np.ndarray], gap: float) -> bool:
    return all(np.linalg.norm(p - q) >= gap for q in placed)


def earthquake(rng: np.random.Generator) -> Spec:
    half = 70.0
    share = (half / 35.0) ** 2  # counts below are per 70 x 70 m, scaled with the area
    prims: list[dict[str, Any]] = [{"type": "ground", "size": _v(2 * half + 10, 2 * half + 10), "texture": 0.5}]
    placed: list[np.ndarray] = []
    # The starting valley: two rows of intact houses along x on both sides of y = 0.
    for side in (-1.0, 1.0):
        x = -half + 5.0
        while x < -5.0:
            length = rng.uniform(5.0, 8.0)
            prims.append({"type": "box", "base": _v(x + length / 2, side * rng.uniform(6.5, 8.0), 0.0),
                          "size": _v(length, rng.uniform(5.0, 7.0), rng.uniform(4.0, 7.0)),
                          "yaw": _r(rng.uniform(-0.1, 0.1)), "texture": 1.2})
            placed.append(np.array([x + length / 2, side * 7.0]))
            x += length + rng.uniform(1.0, 2.5)
    # Collapsed houses: tilted slabs and boxes scattered over the rest of the area.
    houses = len(placed) + round(22 * share)
    while len(placed) < houses:
        p = rng.uniform(-half + 5, half - 5, 2)
        if p[0] < -3.0 and abs(p[1]) < 13.0 or not _far_from(p, placed, 9.0):
            continue
        placed.append(p)
        prims.append({"type": "box", "base": _v(p[0], p[1], -0.5), "size": _v(*rng.uniform([5, 5, 3], [9, 9, 6])),
                      "yaw": _r(rng.uniform(-math.pi, math.pi)), "pitch": _r(rng.uniform(-0.35, 0.35)),
                      "roll": _r(rng.uniform(-0.35, 0.35)), "texture": 1.0})
    # Rubble.
    for _ in range(round(40 * share)):
        p = rng.uniform(-half + 2, half - 2, 2)
        if p[0] < -3.0 and abs(p[1]) < 4.0:
            continue
        size = rng.uniform([0.5, 0.5, 0.3], [2, 2, 1.2])
        prims.append({"type": "box", "base": _v(p[0], p[1], 0.0), "size": _v(*size),
                      "yaw": _r(rng.uniform(-math.pi, math.pi)), "texture": 2.0})
    # The bus at the end of the valley and smooth metal rods sticking out of the rubble.
    prims.append({"type": "bus", "base": _v(2.0, rng.uniform(-2.0, 2.0), 0.0), "yaw": _r(rng.uniform(1.2, 1.9))})
    for _ in range(round(12 * share)):
        p = rng.uniform(-half + 3, half - 3, 2)
        if p[0] < -3.0 and abs(p[1]) < 4.0:
            continue
        top = p + rng.uniform(-1.5, 1.5, 2)
        prims.append({"type": "pole", "start": _v(p[0], p[1], 0.0), "end": _v(top[0], top[1], rng.uniform(3.0, 7.0)),
                      "radius": _r(rng.uniform(0.03, 0.08))})
    return {"name": "earthquake", "bounds": {"lo": _v(-half, -half, 0.0), "hi": _v(half, half, 15.0)},
            "start": {"position": _v(-half + 5.0, 0.0, 1.5), "yaw": 0.0}, "primitives": prims}


#: Rock (m) kept between a new cave tunnel and every tunnel it does not join: tunnels running side by side
#: closer than this left knife-edge fins that no sparse VIO can see head-on.
_MIN_ROCK = 2.0


def _rock_between(p: np.ndarray, q: np.ndarray, radius: float,
                  segments: list[tuple[np.ndarray, np.ndarray, float]]) -> float:
    """Least rock thickness (m) between the tunnel ``p -> q`` and the tunnels not sharing its start ``p``."""
    others = [(a, b, r) for a, b, r in segments
              if min(np.linalg.norm(a - p), np.linalg.norm(b - p)) > 1e-6]
    if not others:
        return math.inf
    a = np.array([o[0] for o in others])
    b = np.array([o[1] for o in others])
    r = np.array([o[2] for o in others])
    axis = p + np.linspace(0.0, 1.0, 40)[:, None] * (q - p)
    return float((segment_distance(axis, a, b) - r[None] - radius).min())


def cave(rng: np.random.Generator) -> Spec:
    half = 40.0
    prims: list[dict[str, Any]] = []
    start = np.array([-half + 6.0, 0.0, 8.0])
    stack: list[tuple[np.ndarray, float, int]] = [(start, 0.0, 0)]
    segments: list[tuple[np.ndarray, np.ndarray, float]] = []
    while stack and len(prims) < 28:
        p, heading, depth = stack.pop()
        for _ in range(8):  # retry directions that leave the area or pass too close to another tunnel
            h = heading + rng.uniform(-0.6, 0.6)
            length = rng.uniform(10.0, 18.0)
            q = p + length * np.array([math.cos(h), math.sin(h), 0.0]) + np.array([0.0, 0.0, rng.uniform(-2.0, 2.0)])
            q[2] = float(np.clip(q[2], 5.0, 15.0))
            radius = _r(rng.uniform(3.0, 4.5))
            if (np.abs(q[:2]) < half - 6.0).all() and _rock_between(p, q, radius, segments) >= _MIN_ROCK:
                break
        else:
            continue
        segments.append((p, q, radius))
        prims.append({"type": "tunnel", "start": _v(*p), "end": _v(*q), "radius": radius, "texture": 0.8})
        stack.append((q, h, depth + 1))
        if depth > 0 and rng.random() < 0.45:
            stack.append((q, h + rng.choice([-1.0, 1.0]) * rng.uniform(0.9, 1.6), depth + 1))
    return {"name": "cave", "bounds": {"lo": _v(-half, -half, 0.0), "hi": _v(half, half, 20.0)},
            "start": {"position": _v(*(start + np.array([1.0, 0.0, 0.0]))), "yaw": 0.0}, "primitives": prims}


def rooftops(rng: np.random.Generator) -> Spec:
    half = 35.0
    prims: list[dict[str, Any]] = [{"type": "ground", "size": _v(2 * half + 10, 2 * half + 10), "texture": 0.4}]
    block, street = 14.0, 5.0
    centers = np.arange(-half + block / 2, half, block + street)
    for cx in centers:
        for cy in centers:
            if abs(cx) < 8 and abs(cy) < 8:
                continue  # the square around the start
            n = rng.integers(1, 3)
            for i in range(n):
                w = block / n
                prims.append({"type": "box", "base": _v(cx - block / 2 + w * (i + 0.5), cy, 0.0),
                              "size": _v(w - 0.5, block - rng.uniform(0, 3), rng.uniform(7.0, 16.0)),
                              "texture": 1.0, "roof_texture": 0.3})
    # Low walls closing the streets so the way on leads over the roofs.
    for c in centers[:-1]:
        g = c + (block + street) / 2
        for k in centers:
            if rng.random() < 0.5:
                prims.append({"type": "box", "base": _v(g, k, 0.0), "size": _v(street + 0.5, 1.0, rng.uniform(6, 10)),
                              "texture": 1.0})
    return {"name": "rooftops", "bounds": {"lo": _v(-half, -half, 0.0), "hi": _v(half, half, 25.0)},
            "start": {"position": _v(0.0, 0.0, 1.5), "yaw": 0.0}, "primitives": prims}


def sparse(rng: np.random.Generator) -> Spec:
    half = 40.0
    prims: list[dict[str, Any]] = [{"type": "ground", "size": _v(2 * half + 10, 2 * half + 10), "texture": 0.3}]
    placed: list[np.ndarray] = [np.array([-half + 5.0, 0.0])]
    tries = 0
    while len(placed) < 36 and tries < 5000:
        tries += 1
        p = rng.uniform(-half + 2, half - 2, 2)
        if not _far_from(p, placed, 8.0):
            continue
        placed.append(p)
        prims.append({"type": "tree", "position": _v(p[0], p[1], 0.0), "trunk_radius": _r(rng.uniform(0.15, 0.4)),
                      "trunk_height": _r(rng.uniform(2.0, 4.0)), "crown_radius": _r(rng.uniform(1.5, 3.0))})
    return {"name": "sparse", "bounds": {"lo": _v(-half, -half, 0.0), "hi": _v(half, half, 10.0)},
            "start": {"position": _v(-half + 5.0, 0.0, 1.5), "yaw": 0.0}, "primitives": prims}


GENERATORS: dict[str, Callable[[np.random.Generator], Spec]] = {
    "earthquake": earthquake,
    "cave": cave,
    "rooftops": rooftops,
    "sparse": sparse,
}


def generate_world_spec(kind: str, seed: int = 0) -> Spec:
    """The world-file mapping of a procedural world ``kind`` (one of :data:`GENERATORS`) for ``seed``."""
    if kind not in GENERATORS:
        raise ValueError(f"unknown world kind {kind!r} (known: {', '.join(GENERATORS)})")
    return GENERATORS[kind](np.random.default_rng(seed))


def generate_world(kind: str, seed: int = 0) -> World:
    """The procedural world ``kind`` for ``seed`` (deterministic)."""
    return world_from_spec(generate_world_spec(kind, seed), source=f"<generated {kind} seed={seed}>")
