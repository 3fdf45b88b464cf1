import json
import socket
import threading

import pytest
import zenoh

from monospheres_daemon.zenoh_config import (
    ADAPTER_CONFIG,
    VEHICLE_CONFIG,
    load_config,
    loopback_endpoint,
    multicast_enabled,
    session_config,
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def get(conf, key):
    return json.loads(conf.get_json(key))


def test_zenoh_default_would_scout_so_we_switch_it_off():
    assert multicast_enabled(zenoh.Config())
    conf = session_config("peer", listen=["tcp/127.0.0.1:7447"], connect=["tcp/127.0.0.1:7448"])
    assert not multicast_enabled(conf)
    assert get(conf, "scouting/gossip/enabled") is False
    assert get(conf, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7448"]
    assert get(conf, "mode") == "peer"


def test_session_config_refuses_a_listening_client_and_unknown_modes():
    with pytest.raises(ValueError, match="client"):
        session_config("client", listen=["tcp/127.0.0.1:7447"])
    with pytest.raises(ValueError, match="mode"):
        session_config("mesh")  # type: ignore[arg-type]
    assert get(session_config("client", listen=[], connect=["tcp/127.0.0.1:1"]), "listen/endpoints") == []


@pytest.mark.parametrize("path", [VEHICLE_CONFIG, ADAPTER_CONFIG], ids=["vehicle", "adapter"])
def test_shipped_configs_scout_nowhere_and_use_loopback(path):
    conf = load_config(path)
    assert not multicast_enabled(conf)
    endpoints = get(conf, "listen/endpoints") + get(conf, "connect/endpoints")
    assert endpoints and all(e.startswith("tcp/127.0.0.1:") for e in endpoints)


def test_loaded_file_is_forced_off_and_unset_listen_listens_nowhere(tmp_path):
    p = tmp_path / "z.json5"
    p.write_text('{ mode: "peer", connect: { endpoints: ["tcp/127.0.0.1:9"] },\n'
                 ' scouting: { multicast: { enabled: true } } }')
    conf = load_config(p)
    assert not multicast_enabled(conf)
    assert get(conf, "listen/endpoints") == []
    assert get(load_config(p, connect=["tcp/127.0.0.1:10"]), "connect/endpoints") == ["tcp/127.0.0.1:10"]


def test_bad_config_files_are_refused_with_the_path(tmp_path):
    broken = tmp_path / "broken.json5"
    broken.write_text("{ mode: ")
    with pytest.raises(ValueError, match="broken.json5: invalid zenoh config"):
        load_config(broken)
    with pytest.raises(ValueError, match="cannot read"):
        load_config(tmp_path / "missing.json5")
    alone = tmp_path / "alone.json5"
    alone.write_text('{ mode: "peer" }')
    with pytest.raises(ValueError, match="neither listen nor connect"):
        load_config(alone)


def test_two_sessions_talk_over_loopback_without_scouting():
    endpoint = loopback_endpoint(free_port())
    got = threading.Event()
    with zenoh.open(session_config("peer", listen=[endpoint])) as a, \
         zenoh.open(session_config("client", listen=[], connect=[endpoint])) as b:  # fmt: skip
        a.declare_subscriber("test/zc", lambda s: got.set() if s.payload.to_bytes() == b"x" else None)
        pub = b.declare_publisher("test/zc")
        for _ in range(100):
            pub.put(b"x")
            if got.wait(0.05):
                break
    assert got.is_set()
