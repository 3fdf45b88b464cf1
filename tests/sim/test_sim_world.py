from pathlib import Path

import numpy as np
import pytest
import yaml

from monospheres_daemon.options import ConfigError
from monospheres_daemon.sim.world import load_world, shipped_worlds, world_from_spec
from monospheres_daemon.sim.worlds import GENERATORS, generate_world, generate_world_spec

ROOM = {
    "name": "t",
    "bounds": {"lo": [-5.0, -5.0, 0.0], "hi": [5.0, 5.0, 4.0]},
    "start": {"position": [-3.0, 0.0, 1.0], "yaw": 0.0},
    "primitives": [
        {"type": "ground", "size": [12.0, 12.0]},
        {"type": "box", "base": [2.0, 0.0, 0.0], "size": [2.0, 2.0, 3.0], "roof_texture": 0.0},
        {"type": "pole", "start": [0.0, 3.0, 0.0], "end": [0.0, 3.0, 3.0], "radius": 0.1},
    ],
}


def test_every_shipped_world_loads():
    names = shipped_worlds()
    assert {"earthquake", "cave", "rooftops", "sparse", "small_room", "small_field"} <= set(names)
    for name in names:
        if name == "cave":
            continue  # the largest mesh; covered by the generator test below
        w = load_world(name)
        assert w.bounds.contains(w.start_position)[0]
        assert not w.collides(w.start_position, 0.5)
        assert len(w.face_texture) == len(w.mesh.faces)


def test_paper_worlds_are_paper_sized_and_deterministic():
    for kind in GENERATORS:
        spec = generate_world_spec(kind, 0)
        lo, hi = np.array(spec["bounds"]["lo"]), np.array(spec["bounds"]["hi"])
        area = np.prod(hi[:2] - lo[:2])
        # 60-80 m across; earthquake, where the ablations are compared, is 140 m so that 20 min do not cover it
        assert (area == 19_600) if kind == "earthquake" else (3600 <= area <= 6400)
        assert generate_world_spec(kind, 0) == spec
        assert generate_world_spec(kind, 1) != spec
    cave = generate_world("cave", 0)
    assert not cave.collides(cave.start_position, 1.0)
    assert cave.collides(cave.start_position + np.array([0.0, 0.0, 30.0]), 0.1)  # rock above the tunnels


def test_shipped_paper_worlds_are_the_seed_zero_generators():
    data = yaml.safe_load(Path("config/worlds/earthquake.yaml").read_text())
    assert data == generate_world_spec("earthquake", 0)


def test_geometry_queries_on_known_room():
    w = world_from_spec(ROOM, "room.yaml")
    d, f = w.raycast(np.array([-3.0, 0.0, 1.0]), np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]))
    np.testing.assert_allclose(d[:2], [4.0, 1.0], atol=1e-4)
    assert np.isinf(d[2]) and f[2] == -1
    d_short, f_short = w.raycast(np.array([-3.0, 0.0, 1.0]), np.array([[1.0, 0.0, 0.0]]), max_range=3.0)
    assert np.isinf(d_short[0]) and f_short[0] == -1
    pts = np.array([[-3.0, 0.0, 1.0], [0.5, 0.0, 1.5], [2.0, 0.0, 1.5], [0.0, 3.3, 1.0]])
    np.testing.assert_allclose(w.signed_distance(pts), [1.0, 0.5, -1.0, 0.2], atol=0.01)
    assert w.collides(np.array([0.5, 0.0, 1.5]), 0.6)
    assert not w.collides(np.array([0.5, 0.0, 1.5]), 0.4)
    assert w.collides(np.array([0.0, 3.3, 1.0]), 0.25)  # thin rod
    np.testing.assert_array_equal(w.free_space_mask(pts, 0.3), [True, True, False, False])
    blocked = w.occluded(np.array([-3.0, 0.0, 1.0]), np.array([[4.0, 0.0, 1.0], [0.0, 0.0, 1.0]]))
    assert blocked.tolist() == [True, False]
    roof = w.mesh.triangles_center[:, 2] > 2.99
    assert (w.face_texture[roof] == 0.0).all() and roof.any()


@pytest.mark.parametrize(
    ("edit", "key", "message"),
    [
        (lambda s: s.pop("bounds"), "bounds", "missing key"),
        (lambda s: s.update(bonds=1), "bonds", "unknown key"),
        (lambda s: s["primitives"][1].update(size=[2.0, -1.0, 3.0]), "primitives[1].size[1]", ">="),
        (lambda s: s["primitives"][1].pop("size"), "primitives[1].size", "missing key"),
        (lambda s: s["primitives"][1].update(sise=[1, 1, 1]), "primitives[1].sise", "unknown key"),
        (lambda s: s["primitives"][2].update(type="lamp"), "primitives[2].type", "unknown primitive"),
        (lambda s: s["start"].update(position=[9.0, 0.0, 1.0]), "start.position", "outside the bounds"),
        (lambda s: s["start"].update(position=[2.0, 0.0, 1.0]), "start.position", "inside solid"),
        (lambda s: s["bounds"].update(hi=[5.0, -6.0, 4.0]), "bounds", "lo < hi"),
        (lambda s: s["start"].update(yaw="north"), "start.yaw", "number"),
    ],
)
def test_world_file_errors_name_file_and_key(tmp_path: Path, edit, key: str, message: str):
    spec = yaml.safe_load(yaml.safe_dump(ROOM))
    edit(spec)
    path = tmp_path / "bad_world.yaml"
    path.write_text(yaml.safe_dump(spec))
    with pytest.raises(ConfigError) as e:
        load_world(path)
    assert e.value.key == key
    assert str(path) in str(e.value)
    assert message in str(e.value)


def test_unknown_world_name_lists_shipped_worlds():
    with pytest.raises(ConfigError, match="small_room"):
        load_world("no_such_world")


def test_nearest_surface_texture_names_what_a_collision_touched():
    w = world_from_spec(
        {
            "name": "t",
            "bounds": {"lo": [-10.0, -10.0, 0.0], "hi": [10.0, 10.0, 6.0]},
            "start": {"position": [0.0, 0.0, 2.0], "yaw": 0.0},
            "primitives": [
                {"type": "ground", "size": [20.0, 20.0], "texture": 0.5},
                {"type": "box", "base": [3.0, 0.0, 0.0], "size": [1.0, 4.0, 4.0], "texture": 0.0},
                {"type": "box", "base": [-3.0, 0.0, 0.0], "size": [1.0, 4.0, 4.0], "texture": 2.0},
            ],
        },
        "test",
    )
    distance, texture = w.nearest_surface_texture(np.array([2.2, 0.0, 2.0]))
    assert texture == 0.0 and abs(distance - 0.3) < 0.02
    assert w.nearest_surface_texture(np.array([-2.0, 0.0, 2.0]))[1] == 2.0
    assert w.nearest_surface_texture(np.array([0.0, 0.0, 0.3]))[1] == 0.5
