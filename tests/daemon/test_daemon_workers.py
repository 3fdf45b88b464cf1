"""The worker services in-process: checkpoints, restore after restart, bad requests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from monospheres_daemon.config import load_settings
from monospheres_daemon.exploration.viewpoint_blocking import Viewpoint
from monospheres_daemon.geometry import R_BODY_FLU_CAM, RigidTransform
from monospheres_daemon.mapping.snapshot import MapSnapshot
from monospheres_daemon.sim.options import camera_model
from monospheres_daemon.sim.sensor import SparseVioSensor
from monospheres_daemon.sim.world import load_world
from monospheres_daemon.workers import (
    ExplorationService,
    MapFrameRequest,
    MappingService,
    MapReply,
    PlanReply,
    PlanRequest,
    SaveReply,
    SaveRequest,
    WorkerError,
    _guarded,
)


def _frames(n: int):
    s = load_settings()
    sensor = SparseVioSensor(load_world("small_room"), camera_model(s.sim.camera), s.sim.sensor)
    for k in range(1, n + 1):
        body = RigidTransform.from_yaw(0.0, np.array([-6.0 + 0.1 * k, 0.0, 1.5]))
        yield sensor.observe(body @ RigidTransform(R_BODY_FLU_CAM, np.zeros(3)), 0.05 * k)


def test_mapping_checkpoints_on_schedule_and_a_restart_loads_it(tmp_path: Path):
    settings = load_settings()
    path = tmp_path / "map.npz"
    clock = [0.0]
    service = MappingService(settings.mapping, 0, str(path), 1.0, clock=lambda: clock[0])
    replies = []
    for frame in _frames(6):
        clock[0] += 0.3
        replies.append(service.handle(MapFrameRequest(frame)))
    assert all(isinstance(r, MapReply) for r in replies)
    assert path.exists()  # 1.8 s of frames with a 1 s period: saved once on the way
    saved = service.handle(SaveRequest())
    assert isinstance(saved, SaveReply) and saved.ok
    restarted = MappingService(settings.mapping, 0, str(path), 1.0)
    assert restarted.map.version == service.map.version
    assert np.array_equal(restarted.map.snapshot().obstacle_points, service.map.snapshot().obstacle_points)


def test_a_damaged_checkpoint_starts_an_empty_map(tmp_path: Path):
    path = tmp_path / "map.npz"
    path.write_bytes(b"not a map")
    assert MappingService(load_settings().mapping, 0, str(path), 1.0).map.version == 0


def test_exploration_restores_blocked_viewpoints_and_answers_bad_requests():
    s = load_settings()
    service = ExplorationService(s.exploration, ((-9.0, -9.0, 0.0), (9.0, 9.0, 5.0)), 0.8, 0)
    empty = MapSnapshot(0.0, 0, np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3)),
                        np.zeros(0), np.zeros((0, 3)))
    visited = (Viewpoint(np.array([1.0, 2.0, 1.5]), 0.5),)
    reply = service.handle(PlanRequest(empty, np.array([0.0, 0.0, 1.5]), 0.0, 1.0, restore=visited))
    assert isinstance(reply, PlanReply)
    assert len(reply.blocked) == 1 and np.allclose(reply.blocked[0].position, visited[0].position)
    assert reply.decision.stamp == 1.0
    assert isinstance(service.handle("nonsense"), WorkerError)
    boom = _guarded(lambda r: 1 / 0)("x")
    assert isinstance(boom, WorkerError) and "ZeroDivisionError" in boom.reason
