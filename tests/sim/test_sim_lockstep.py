import json

import pytest

from monospheres_daemon.config import load_settings
from monospheres_daemon.sim.lockstep import Ablations, LockstepLoop
from monospheres_daemon.sim.run_report import write_report
from monospheres_daemon.sim.world import load_world


@pytest.fixture(scope="module")
def small_field_run():
    world = load_world("small_field")
    return world, LockstepLoop(load_settings(), world, seed=0).run(40.0)


def test_closed_loop_explores_without_collision(small_field_run):
    _, result = small_field_run
    assert not result.collided
    areas = [a for a in result.record.areas if a == a]
    assert areas[-1] > areas[4] > 0.0  # explored area keeps growing after the first seconds
    assert result.counters["goals"] >= 2
    assert result.end_reason in ("time limit", "exploration done")
    assert result.counters["map_updates"] >= 0.9 * 5.0 * result.sim_seconds  # mapping at 5 Hz throughout
    assert result.explored_volume_m3 > 0.0
    assert result.record.path_length > 5.0
    period = load_settings().sim.lockstep.metrics_period
    assert len(result.trajectory) >= int(result.sim_seconds / period) - 1  # one sample per metrics period


def test_summary_and_report_files(small_field_run, tmp_path):
    world, result = small_field_run
    summary = result.summary()
    for key in ("explored_area_m2", "explored_volume_m3", "collided", "sim_seconds", "wall_seconds",
                "path_length_m", "compute_ms"):
        assert key in summary
    paths = write_report(tmp_path, summary, result.snapshot, result.trajectory, result.visited, result.blocked,
                         world)
    assert sorted(p.name for p in paths) == ["explored_area.png", "map_topdown.png", "run.json"]
    data = json.loads((tmp_path / "run.json").read_text())
    assert data["explored_area_m2"] == pytest.approx(result.explored_area_m2)
    assert len(data["series"]["stamp"]) == len(data["series"]["explored_area_m2"])
    moves = {k: v for k, v in data["counters"].items() if k.startswith("moves_")}
    assert set(moves) == {"moves_straight", "moves_bridge", "moves_look", "moves_trail"}
    assert all(isinstance(v, int) and v >= 0 for v in moves.values())
    assert all(p.stat().st_size > 10_000 for p in paths if p.suffix == ".png")


def test_ablations_switch_the_components_off():
    s = Ablations(no_fff=True, no_dbof=True, no_ovde=True, no_vpb=True).apply(load_settings())
    assert not s.control.forward_facing
    assert not s.mapping.dbof_enabled
    assert not s.mapping.ovde.enabled
    assert not s.exploration.blocking_enabled
    assert Ablations(no_ovde=True).label == "no-ovde" and Ablations().label == "full"


def test_run_ends_at_the_time_limit():
    world = load_world("small_field")
    result = LockstepLoop(load_settings(), world, seed=1).run(3.0)
    assert result.sim_seconds == pytest.approx(3.0)
    assert result.end_reason == "time limit"


def test_setpoints_in_the_drifted_frame_are_flown_in_the_truth():
    import numpy as np

    from monospheres_daemon.control.setpoint import Setpoint
    from monospheres_daemon.geometry import RigidTransform
    from monospheres_daemon.sim.lockstep import _setpoint_in_truth

    drift = RigidTransform.from_yaw(0.1, np.array([1.0, 0.0, 0.0]))  # T_vio_world
    truth_goal = np.array([5.0, 2.0, 1.0])
    sp = Setpoint(drift.apply(truth_goal), np.zeros(3), np.zeros(3), yaw=0.5)
    flown = _setpoint_in_truth(sp, drift)
    np.testing.assert_allclose(flown.position, truth_goal, atol=1e-12)
    assert flown.yaw == pytest.approx(0.4)
