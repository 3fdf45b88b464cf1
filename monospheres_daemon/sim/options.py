"""Options of the simulator: camera, sensor model, dynamics, battery."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from monospheres_daemon.geometry import CameraModel
from monospheres_daemon.options import option


@dataclass(frozen=True)
class CameraOptions:
    """The simulated camera (the paper's Bluefox with a fisheye lens)."""

    model: Literal["pinhole", "equidistant"] = option("equidistant", doc="pinhole | equidistant")
    width: int = option(752, lo=16, hi=10_000, unit="px", doc="image width")
    height: int = option(480, lo=16, hi=10_000, unit="px", doc="image height")
    fx: float = option(227.4, lo=1.0, hi=100_000.0, unit="px", doc="focal length x")
    fy: float = option(227.4, lo=1.0, hi=100_000.0, unit="px", doc="focal length y")
    cx: float = option(376.0, lo=0.0, hi=10_000.0, unit="px", doc="principal point x")
    cy: float = option(240.0, lo=0.0, hi=10_000.0, unit="px", doc="principal point y")
    distortion: tuple[float, float, float, float] = option((0.0, 0.0, 0.0, 0.0), doc="k1..k4 or k1 k2 p1 p2")


@dataclass(frozen=True)
class SimOptions:
    """Simulator settings."""

    camera: CameraOptions = option(CameraOptions(), doc="simulated camera")
    frame_rate: float = option(20.0, lo=1.0, hi=200.0, unit="Hz", doc="VIO point frames per second")


def camera_model(options: CameraOptions) -> CameraModel:
    """The :class:`CameraModel` described by ``options``."""
    return CameraModel(
        model=options.model,
        width=options.width,
        height=options.height,
        fx=options.fx,
        fy=options.fy,
        cx=options.cx,
        cy=options.cy,
        distortion=options.distortion,
    )
