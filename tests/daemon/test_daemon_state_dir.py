from pathlib import Path

from monospheres_daemon.daemon import set_aside_previous_map


def test_an_earlier_runs_map_is_set_aside_whole_and_a_fresh_state_dir_is_left_alone(tmp_path: Path):
    assert set_aside_previous_map(tmp_path) is None
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "map.npz").write_bytes(b"old map")
    (tmp_path / "map.previous.npz").write_bytes(b"older map")
    moved = set_aside_previous_map(tmp_path)
    assert moved == tmp_path / "map.previous.npz"
    assert moved.read_bytes() == b"old map"  # the newest earlier map is the one kept
    assert not (tmp_path / "map.npz").exists()  # the mapping worker starts empty
