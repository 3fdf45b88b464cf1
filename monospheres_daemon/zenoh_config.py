"""Zenoh session configs with the project's network hygiene: no scouting, explicit endpoints.

Zenoh's defaults announce the session by UDP multicast and listen on every interface. Every config built or
loaded here switches multicast scouting and gossip off and names its listen and connect endpoints, so a
session only talks to the endpoints written down (loopback unless a radio link is configured on purpose).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import zenoh

from monospheres_daemon.config import CONFIG_DIR

Mode = Literal["peer", "client", "router"]

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
VEHICLE_CONFIG = CONFIG_DIR / "zenoh" / "vehicle.json5"
ADAPTER_CONFIG = CONFIG_DIR / "zenoh" / "adapter.json5"


def loopback_endpoint(port: int) -> str:
    """The TCP endpoint ``tcp/127.0.0.1:<port>``."""
    return f"tcp/127.0.0.1:{port}"


def session_config(
    mode: Mode = "peer",
    listen: Sequence[str] = (DEFAULT_ENDPOINT,),
    connect: Sequence[str] = (),
) -> zenoh.Config:
    """A config for ``mode`` that listens on exactly ``listen`` and connects to exactly ``connect``.

    A client cannot listen: pass ``listen=()`` with ``mode="client"``.
    """
    if mode not in ("peer", "client", "router"):
        raise ValueError(f"zenoh mode must be peer, client or router, got {mode!r}")
    if mode == "client" and listen:
        raise ValueError("a zenoh client does not listen: pass listen=()")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    _set_endpoints(conf, listen, connect)
    return enforce_no_scouting(conf)


def load_config(
    path: Path | str,
    *,
    listen: Sequence[str] | None = None,
    connect: Sequence[str] | None = None,
) -> zenoh.Config:
    """Load a json5 config file, optionally replace its endpoints, and switch scouting off whatever it says.

    A file that does not set ``listen/endpoints`` listens nowhere (zenoh's default would be every interface).

    Raises:
        ValueError: the file cannot be read or parsed, or it names no endpoint at all.
    """
    p = Path(path)
    try:
        conf = zenoh.Config.from_json5(p.read_text())
    except OSError as e:
        raise ValueError(f"{p}: cannot read zenoh config: {e.strerror}") from e
    except zenoh.ZError as e:
        raise ValueError(f"{p}: invalid zenoh config: {e}") from e
    file_listen = conf.get_json("listen/endpoints")
    unset_listen = file_listen == zenoh.Config().get_json("listen/endpoints")  # zenoh's listen-everywhere default
    _set_endpoints(
        conf,
        listen if listen is not None else ([] if unset_listen else _endpoints(conf, "listen")),
        connect if connect is not None else _endpoints(conf, "connect"),
    )
    if not _endpoints(conf, "listen") and not _endpoints(conf, "connect"):
        raise ValueError(f"{p}: names neither listen nor connect endpoints (scouting is off, so it would be alone)")
    return enforce_no_scouting(conf)


def enforce_no_scouting(conf: zenoh.Config) -> zenoh.Config:
    """Switch multicast scouting and gossip off in ``conf`` (in place) and return it."""
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return conf


def multicast_enabled(conf: zenoh.Config) -> bool:
    """Whether ``conf`` would scout by multicast (zenoh's default when unset)."""
    value = json.loads(conf.get_json("scouting/multicast/enabled"))
    return value is None or bool(value)


def _endpoints(conf: zenoh.Config, which: str) -> list[str]:
    value = json.loads(conf.get_json(f"{which}/endpoints"))
    if isinstance(value, dict):  # per-mode form {"peer": [...], "router": [...]}
        mode = json.loads(conf.get_json("mode")) or "peer"
        value = value.get(mode)
    return list(value or [])


def _set_endpoints(conf: zenoh.Config, listen: Sequence[str], connect: Sequence[str]) -> None:
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
