"""The report of one exploration run: ``run.json`` and pictures (top-down map, explored area over time)."""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import PatchCollection
from matplotlib.patches import Circle, Rectangle

from monospheres_daemon.exploration.viewpoint_blocking import Viewpoint
from monospheres_daemon.geometry import FloatArray
from monospheres_daemon.mapping.snapshot import MapSnapshot
from monospheres_daemon.sim.world import World


def write_report(
    out_dir: Path,
    summary: dict[str, Any],
    snapshot: MapSnapshot,
    trajectory: FloatArray,
    visited: list[Viewpoint],
    blocked: list[Viewpoint],
    world: World,
) -> list[Path]:
    """Write ``run.json``, ``map_topdown.png`` and ``explored_area.png`` into ``out_dir``; returns their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [write_json(out_dir / "run.json", summary)]
    paths.append(_map_picture(out_dir / "map_topdown.png", summary, snapshot, trajectory, visited, blocked, world))
    paths.append(_area_picture(out_dir / "explored_area.png", summary))
    return paths


def write_json(path: Path, data: dict[str, Any]) -> Path:
    """Atomically write ``data`` as JSON (NaN and inf become null)."""
    text = json.dumps(_finite(data), indent=2)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as f:
        f.write(text + "\n")
    os.replace(tmp, path)
    return path


def _finite(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, np.generic):
        return _finite(x.item())
    if isinstance(x, np.ndarray):
        return _finite(x.tolist())
    return x


def _map_picture(path: Path, summary: dict[str, Any], snapshot: MapSnapshot, trajectory: FloatArray,
                 visited: list[Viewpoint], blocked: list[Viewpoint], world: World) -> Path:
    fig, ax = plt.subplots(figsize=(9, 8), dpi=110)
    lo, hi = world.bounds.lo, world.bounds.hi
    ax.add_patch(Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], fill=False, ls="--", lw=1, ec="0.4",
                           label="exploration box"))
    if len(snapshot.sphere_radii):
        circles = [Circle((c[0], c[1]), r) for c, r in zip(snapshot.sphere_centers, snapshot.sphere_radii,
                                                             strict=True)]
        ax.add_collection(PatchCollection(circles, facecolor="tab:blue", edgecolor="none", alpha=0.12))
    pts = snapshot.obstacle_points
    if len(pts):
        sc = ax.scatter(pts[:, 0], pts[:, 1], c=pts[:, 2], s=1.5, cmap="viridis", label="obstacle points")
        fig.colorbar(sc, ax=ax, shrink=0.7, label="obstacle height z [m]")
    fr = snapshot.frontiers
    if len(fr):
        ax.scatter(fr[:, 0], fr[:, 1], s=6, c="magenta", marker="x", lw=0.8, label="frontiers")
    traj = np.asarray(trajectory).reshape(-1, 3)
    if len(traj):
        ax.plot(traj[:, 0], traj[:, 1], c="tab:red", lw=1.2, label="trajectory")
        ax.plot(*traj[0, :2], "o", c="tab:red", ms=6)
    for vps, colour, label in ((visited, "tab:green", "visited viewpoints"), (blocked, "black", "blocked")):
        if vps:
            p = np.array([v.position for v in vps])
            h = np.array([v.heading for v in vps])
            ax.quiver(p[:, 0], p[:, 1], np.cos(h), np.sin(h), color=colour, scale=25, width=0.004, label=label)
    ax.set_aspect("equal")
    ax.set_xlim(lo[0] - 2, hi[0] + 2)
    ax.set_ylim(lo[1] - 2, hi[1] + 2)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    area = summary.get("explored_area_m2") or 0.0
    ax.set_title(f"{summary.get('world', world.name)} · {summary.get('method', '')} · "
                 f"A = {area:.0f} m² · {summary.get('end_reason', '')}", fontsize=10)
    ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _area_picture(path: Path, summary: dict[str, Any]) -> Path:
    series = summary.get("series", {})
    t = np.asarray(series.get("stamp", []), dtype=float)
    area = np.asarray([np.nan if a is None else a for a in series.get("explored_area_m2", [])], dtype=float)
    fig, ax = plt.subplots(figsize=(7, 3.5), dpi=110)
    if len(t) and len(area) == len(t):
        ax.plot(t / 60.0, area, c="tab:blue")
    ax.set_xlabel("time [min]")
    ax.set_ylabel("explored area A [m²]")
    ax.grid(alpha=0.3)
    ax.set_title(f"{summary.get('world', '')} · {summary.get('method', '')}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
