from pathlib import Path

import pytest

from monospheres_daemon.config import DEFAULT_CONFIG, Settings, load_settings, read_yaml
from monospheres_daemon.exploration.options import ExplorationOptions
from monospheres_daemon.mapping.options import MappingOptions
from monospheres_daemon.options import ConfigError, defaults_of, parse_options


def test_default_yaml_matches_code_defaults():
    s = load_settings()
    assert s.mapping == MappingOptions()
    assert s.exploration == ExplorationOptions()
    assert read_yaml(DEFAULT_CONFIG) == {
        name: defaults_of(type(getattr(s, name))) for name in Settings.__dataclass_fields__
    }


def test_user_file_overrides_one_key(tmp_path: Path):
    p = tmp_path / "user.yaml"
    p.write_text("mapping:\n  r_min: 2.0\n  ovde:\n    enabled: false\n")
    s = load_settings(p)
    assert s.mapping.r_min == 2.0
    assert s.mapping.ovde.enabled is False
    assert s.mapping.xi == MappingOptions().xi


@pytest.mark.parametrize(
    ("text", "key", "message"),
    [
        ("mapping:\n  r_mni: 2.0\n", "mapping.r_mni", "unknown key"),
        ("mapping:\n  ovde:\n    distnce: 3\n", "mapping.ovde.distnce", "unknown key"),
        ("mapping:\n  r_min: fast\n", "mapping.r_min", "must be a number"),
        ("mapping:\n  r_min: -1\n", "mapping.r_min", ">="),
        ("mapping:\n  new_spheres_per_update: 1.5\n", "mapping.new_spheres_per_update", "integer"),
        ("mapping:\n  dbof_enabled: 1\n", "mapping.dbof_enabled", "true or false"),
        ("sim:\n  camera:\n    model: kannala\n", "sim.camera.model", "one of"),
        ("sim:\n  camera:\n    distortion: [0, 0]\n", "sim.camera.distortion", "4 elements"),
        ("mapping: [1, 2]\n", "mapping", "mapping"),
        ("mapping:\n  r_min: .nan\n", "mapping.r_min", "finite"),
    ],
)
def test_bad_user_file_names_key_and_file(tmp_path: Path, text: str, key: str, message: str):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_settings(p)
    assert e.value.key == key
    assert str(p) in str(e.value)
    assert message in str(e.value)


def test_missing_key_is_refused():
    data = defaults_of(MappingOptions)
    del data["xi"]
    with pytest.raises(ConfigError, match="mapping.xi: missing key"):
        parse_options(MappingOptions, data, source="x.yaml", prefix="mapping")


def test_invalid_yaml_is_a_config_error(tmp_path: Path):
    p = tmp_path / "broken.yaml"
    p.write_text("mapping: {r_min: [\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_settings(p)


def test_settings_are_immutable():
    s = load_settings()
    with pytest.raises(AttributeError):
        s.mapping.r_min = 3.0  # type: ignore[misc]
