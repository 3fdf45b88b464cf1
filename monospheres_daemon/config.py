"""The daemon's settings: ``config/default.yaml`` overlaid with a user file, as typed immutable structs.

``config/default.yaml`` must name every option (it is the documented reference); a user file
(for example ``config/px4_sitl.yaml``) names only what it changes. Unknown keys, wrong types and
out-of-range values fail at start-up with a :class:`ConfigError` naming the key and the file.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from monospheres_daemon.control.options import ControlOptions, MissionOptions
from monospheres_daemon.daemon_options import DaemonOptions
from monospheres_daemon.exploration.options import ExplorationOptions
from monospheres_daemon.ground_station_commands import CommandOptions
from monospheres_daemon.mapping.options import MappingOptions
from monospheres_daemon.options import ConfigError, merge_overrides, parse_options
from monospheres_daemon.sim.options import SimOptions
from monospheres_daemon.vehicle.options import VehicleOptions
from vio_adapters.options import VioAdapterOptions

#: The repository's config directory (shipped next to the package).
CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"
DEFAULT_CONFIG = CONFIG_DIR / "default.yaml"


@dataclass(frozen=True)
class Settings:
    """All options, one struct per subsystem."""

    mapping: MappingOptions
    exploration: ExplorationOptions
    control: ControlOptions
    mission: MissionOptions
    sim: SimOptions
    vio: VioAdapterOptions
    commands: CommandOptions
    vehicle: VehicleOptions
    daemon: DaemonOptions


def read_yaml(path: Path) -> dict[str, Any]:
    """Read a YAML mapping; a syntax error or a non-mapping top level is a :class:`ConfigError`."""
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as e:
        raise ConfigError(str(path), "<file>", f"cannot read: {e.strerror}") from e
    except yaml.YAMLError as e:
        raise ConfigError(str(path), "<file>", f"invalid YAML: {e}") from e
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise ConfigError(str(path), "<root>", "must be a mapping")
    return dict(data)


def load_settings(path: Path | str | None = None, overrides: Mapping[str, Any] | None = None) -> Settings:
    """Load ``default.yaml``, overlay the user file at ``path`` and then ``overrides``.

    Errors name the file whose key is wrong: the user file for unknown or bad keys it sets,
    ``default.yaml`` for a key missing there.
    """
    base = read_yaml(DEFAULT_CONFIG)
    parse_options(Settings, base, source=str(DEFAULT_CONFIG))  # the reference must be complete
    source = str(DEFAULT_CONFIG)
    data: dict[str, Any] = base
    if path is not None:
        user_path = Path(path)
        user = read_yaml(user_path)
        source = str(user_path)
        _check_known(user, base, source, "")
        data = merge_overrides(data, user)
    if overrides:
        source = f"{source} (+ overrides)"
        _check_known(dict(overrides), base, source, "")
        data = merge_overrides(data, overrides)
    return parse_options(Settings, data, source=source)


def _check_known(user: Mapping[str, Any], base: Mapping[str, Any], source: str, prefix: str) -> None:
    for k, v in user.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if k not in base:
            raise ConfigError(source, key, f"unknown key (known keys: {', '.join(sorted(map(str, base)))})")
        if isinstance(v, Mapping) and isinstance(base[k], Mapping):
            _check_known(v, base[k], source, key)
