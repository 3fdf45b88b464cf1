"""Greedy next-best-view selection (Section V): most frontiers for the least path cost.

Score of a candidate = ``frontiers_seen * exp(-cost_discount * path_cost)``, with ``path_cost`` the
clearance-weighted graph cost (m) of reaching it from the vehicle (one Dijkstra search, reused for all
candidates). Halving the score costs ``ln 2 / cost_discount`` metres of path (about 14 m at 0.05 1/m),
so a nearby view of few frontiers beats a distant view of slightly more.
"""

from __future__ import annotations

import numpy as np

from monospheres_daemon.exploration.options import ExplorationOptions
from monospheres_daemon.exploration.sphere_graph_planner import GraphSearch, SphereGraph
from monospheres_daemon.exploration.viewpoints import ViewpointCandidates
from monospheres_daemon.geometry import FloatArray


def viewpoint_scores(
    candidates: ViewpointCandidates,
    graph: SphereGraph,
    search: GraphSearch,
    options: ExplorationOptions,
) -> tuple[FloatArray, FloatArray]:
    """``(path_costs, scores)`` of the candidates, ``(N,)`` each; unreachable ones score 0."""
    costs = graph.leg_costs(search, candidates.positions, candidates.spheres)
    scores = candidates.frontiers_seen * np.exp(-options.cost_discount * costs)
    return costs, np.where(np.isfinite(costs), scores, 0.0)


def ranked_viewpoints(scores: FloatArray) -> np.ndarray:
    """Candidate indices from the best score down, ties broken by the lower index."""
    return np.argsort(-np.asarray(scores), kind="stable")
