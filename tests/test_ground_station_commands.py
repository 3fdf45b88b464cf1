import asyncio
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import uuid
from collections.abc import Mapping
from pathlib import Path

import pytest
import zenoh

from monospheres_daemon.ground_station_commands import (
    COMMAND_NAMES,
    DISABLED_REASON,
    MAX_REQUEST_BYTES,
    AsyncioCommandBridge,
    CommandOptions,
    CommandReply,
    CommandServer,
    MalformedCommand,
    decode_reply,
    encode_request,
)
from monospheres_daemon.zenoh_config import load_config, loopback_endpoint, session_config

REPO = Path(__file__).resolve().parent.parent
ENABLED = CommandOptions(enabled=True)


class FakeMission:
    """A thread-safe stand-in for the mission state machine: refuses what a real one would."""

    def __init__(self) -> None:
        self.state = "idle"
        self.calls: list[tuple[str, dict]] = []
        self.threads: set[int] = set()
        self._lock = threading.Lock()

    def __call__(self, command: str, args: Mapping) -> CommandReply:
        with self._lock:
            self.calls.append((command, dict(args)))
            self.threads.add(threading.get_ident())
            allowed = {
                "start": {"idle"},
                "pause": {"exploring", "returning"},
                "resume": {"paused"},
                "return_home": {"exploring", "paused"},
                "land": {"exploring", "paused", "returning"},
                "abort": {"idle", "exploring", "paused", "returning", "landing"},
            }[command]
            if self.state not in allowed:
                return CommandReply(False, f"cannot {command} while {self.state}")
            self.state = {
                "start": "exploring",
                "pause": "paused",
                "resume": "exploring",
                "return_home": "returning",
                "land": "landing",
                "abort": "aborted",
            }[command]
            return CommandReply(True, f"now {self.state}")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def endpoint():
    return loopback_endpoint(free_port())


@pytest.fixture(scope="module")
def vehicle_session(endpoint):
    session = zenoh.open(session_config(mode="peer", listen=(endpoint,)))
    yield session
    session.close()


@pytest.fixture(scope="module")
def gcs_session(vehicle_session, endpoint):
    session = zenoh.open(session_config(mode="client", listen=(), connect=(endpoint,)))
    yield session
    session.close()


@pytest.fixture
def vehicle_id():
    return f"uav{uuid.uuid4().hex[:8]}"


def ask(session: zenoh.Session, key: str, payload: bytes = b"", with_source: bool = True) -> list:
    """Send one query and return the replies as decoded dicts (ok) or ("err", text)."""
    if with_source:
        querier = session.declare_querier(key, timeout=3.0)
        replies = querier.get(payload=payload, source_info=zenoh.SourceInfo(querier.id, 0))
    else:
        replies = session.get(key, payload=payload, timeout=3.0)
    out = []
    for r in replies:
        if r.ok is not None:
            out.append(json.loads(r.ok.payload.to_bytes()))
        else:
            out.append(("err", r.err.payload.to_string()))
    return out


def command(session: zenoh.Session, vehicle_id: str, name: str, payload: bytes | None = None, **kw: object) -> dict:
    body = encode_request() if payload is None else payload
    replies = ask(session, f"monospheres/{vehicle_id}/cmd/{name}", body, **kw)
    assert len(replies) == 1, replies
    return replies[0]


def test_commands_follow_the_handler(vehicle_session, gcs_session, vehicle_id):
    mission = FakeMission()
    flight = [
        ("pause", False), ("start", True), ("start", False), ("pause", True), ("resume", True),
        ("return_home", True), ("resume", False), ("land", True), ("land", False), ("abort", True),
    ]
    with CommandServer(vehicle_session, vehicle_id, ENABLED, mission) as server:
        for name, accepted in flight:
            reply = command(gcs_session, vehicle_id, name)
            assert reply["command"] == name
            assert reply["vehicle"] == vehicle_id
            assert reply["accepted"] is accepted, reply
            assert reply["reason"]
        assert [c for c, _ in mission.calls] == [c for c, _ in flight]
        assert server.counts == {"accepted": 6, "refused": 4, "malformed": 0}
    assert {c for c, _ in flight} == set(COMMAND_NAMES)


def test_land_while_landing_gives_the_handlers_reason(vehicle_session, gcs_session, vehicle_id):
    mission = FakeMission()
    mission.state = "landing"
    with CommandServer(vehicle_session, vehicle_id, ENABLED, mission):
        reply = command(gcs_session, vehicle_id, "land")
    assert reply == {"vehicle": vehicle_id, "command": "land", "accepted": False, "reason": "cannot land while landing"}


def test_disabled_commands_are_refused_without_asking_the_handler(vehicle_session, gcs_session, vehicle_id):
    mission = FakeMission()
    with CommandServer(vehicle_session, vehicle_id, CommandOptions(enabled=False), mission):
        replies = [command(gcs_session, vehicle_id, name) for name in COMMAND_NAMES]
    assert all(r["accepted"] is False and r["reason"] == DISABLED_REASON for r in replies)
    assert mission.calls == []


def test_commands_outside_the_allow_list_are_refused(vehicle_session, gcs_session, vehicle_id):
    mission = FakeMission()
    mission.state = "exploring"
    options = CommandOptions(enabled=True, allowed_commands=("land", "abort"))
    with CommandServer(vehicle_session, vehicle_id, options, mission):
        pause = command(gcs_session, vehicle_id, "pause")
        land = command(gcs_session, vehicle_id, "land")
    assert pause["accepted"] is False and "allowed_commands" in pause["reason"]
    assert land["accepted"] is True
    assert [c for c, _ in mission.calls] == ["land"]


def test_peer_allow_list(vehicle_session, gcs_session, vehicle_id):
    mission = FakeMission()
    me = str(gcs_session.zid())
    allow_me = CommandOptions(enabled=True, allowed_peers=(me.upper(),))
    allow_other = CommandOptions(enabled=True, allowed_peers=("1234abcd",))
    with CommandServer(vehicle_session, vehicle_id, allow_me, mission):
        anonymous = command(gcs_session, vehicle_id, "start", with_source=False)
        known = command(gcs_session, vehicle_id, "start")
    with CommandServer(vehicle_session, vehicle_id, allow_other, mission):
        stranger = command(gcs_session, vehicle_id, "pause")
    assert anonymous["accepted"] is False and "no source info" in anonymous["reason"]
    assert known["accepted"] is True
    assert stranger["accepted"] is False and me in stranger["reason"]
    assert [c for c, _ in mission.calls] == ["start"]


@pytest.mark.parametrize(
    ("payload", "why"),
    [
        (b"land now", "not JSON"),
        (b"\xff\xfe{}", "not JSON"),
        (b"[1, 2]", "JSON object"),
        (b'{"args": {}, "force": true}', "unknown fields"),
        (b'{"version": 2}', "version"),
        (b'{"version": true}', "version"),
        (b'{"args": [1]}', "args must be"),
        (b'{"args": {"altitude": [1, 2]}}', "altitude"),
        (b'{"args": {"altitude": NaN}}', "not JSON"),
        (b'{"args": {"": 1}}', "empty"),
        (b'{"args": {"a": "' + b"x" * MAX_REQUEST_BYTES + b'"}}', "exceeds"),
    ],
)
def test_malformed_payloads_are_refused_with_a_reason(vehicle_session, gcs_session, vehicle_id, payload, why):
    mission = FakeMission()
    with CommandServer(vehicle_session, vehicle_id, ENABLED, mission) as server:
        reply = command(gcs_session, vehicle_id, "start", payload=payload)
        assert server.counts["malformed"] == 1
    assert reply["accepted"] is False
    assert reply["reason"].startswith("malformed command") and why in reply["reason"]
    assert mission.calls == []


def test_arguments_reach_the_handler(vehicle_session, gcs_session, vehicle_id):
    mission = FakeMission()
    args = {"altitude": 2.5, "label": "north", "fast": False, "note": None}
    with CommandServer(vehicle_session, vehicle_id, ENABLED, mission):
        assert command(gcs_session, vehicle_id, "start", payload=encode_request(args))["accepted"]
        assert command(gcs_session, vehicle_id, "pause", payload=b"")["accepted"]  # empty payload: no arguments
    assert mission.calls == [("start", args), ("pause", {})]


def test_unknown_command_and_wildcard_queries(vehicle_session, gcs_session, vehicle_id):
    mission = FakeMission()
    with CommandServer(vehicle_session, vehicle_id, ENABLED, mission):
        unknown = command(gcs_session, vehicle_id, "fly")
        wildcard = ask(gcs_session, f"monospheres/{vehicle_id}/cmd/*")
        fleet = ask(gcs_session, "monospheres/*/cmd/start")
    assert unknown["accepted"] is False and "unknown command" in unknown["reason"]
    assert len(wildcard) == 1 and wildcard[0][0] == "err" and "name one command" in wildcard[0][1]
    assert len(fleet) == 1 and fleet[0]["vehicle"] == vehicle_id and fleet[0]["accepted"] is True
    assert [c for c, _ in mission.calls] == ["start"]


def test_a_failing_handler_is_a_refusal(vehicle_session, gcs_session, vehicle_id):
    def broken(command: str, args: Mapping) -> CommandReply:
        raise RuntimeError("state machine exploded")

    with CommandServer(vehicle_session, vehicle_id, ENABLED, broken) as server:
        reply = command(gcs_session, vehicle_id, "start")
        assert server.counts["refused"] == 1
    assert reply["accepted"] is False and "state machine exploded" in reply["reason"]


# --- the asyncio bridge ------------------------------------------------------------------------------


@pytest.fixture
def running_loop():
    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()
    yield loop, thread
    loop.call_soon_threadsafe(loop.stop)
    thread.join(timeout=5)
    loop.close()


def test_bridge_runs_the_handler_on_the_loop_thread(vehicle_session, gcs_session, vehicle_id, running_loop):
    loop, thread = running_loop
    mission = FakeMission()
    bridge = AsyncioCommandBridge(loop, mission, timeout_s=2.0)
    with CommandServer(vehicle_session, vehicle_id, ENABLED, bridge):
        assert command(gcs_session, vehicle_id, "start")["accepted"] is True
        assert command(gcs_session, vehicle_id, "resume")["accepted"] is False
    assert mission.threads == {thread.ident}


def test_bridge_withdraws_a_command_the_loop_did_not_take():
    loop = asyncio.new_event_loop()  # never running: a stalled daemon
    mission = FakeMission()
    try:
        reply = AsyncioCommandBridge(loop, mission, timeout_s=0.1)("land", {})
        loop.run_until_complete(asyncio.sleep(0.01))  # the loop wakes up later: the command must not run late
    finally:
        loop.close()
    assert reply.accepted is False and "not executed" in reply.reason
    assert mission.calls == []


def test_bridge_on_a_closed_loop():
    loop = asyncio.new_event_loop()
    loop.close()
    reply = AsyncioCommandBridge(loop, FakeMission(), timeout_s=0.1)("land", {})
    assert reply.accepted is False and "not running" in reply.reason


def test_bridge_reports_a_handler_that_returns_the_wrong_type(running_loop):
    loop, _ = running_loop
    reply = AsyncioCommandBridge(loop, lambda c, a: True, timeout_s=2.0)("land", {})
    assert reply.accepted is False and "not CommandReply" in reply.reason


# --- monospheres cmd, end to end -----------------------------------------------------------------------


#: ``monospheres cmd ...`` through cli.main with only the ``cmd`` registration kept, so the test does not depend on
#: the other commands' modules.
CLI_DRIVER = (
    "import sys; from monospheres_daemon import cli; "
    "cli.COMMANDS[:] = [c for c in cli.COMMANDS if c[0] == ('cmd',)]; "
    "assert cli.COMMANDS, 'cmd is not registered in cli.COMMANDS'; "
    "sys.exit(cli.main(sys.argv[1:]))"
)


def run_cli(*args: str, timeout: float = 20.0) -> subprocess.CompletedProcess:
    proc = subprocess.Popen(
        [sys.executable, "-c", CLI_DRIVER, "cmd", *args],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def test_cli_accepted_refused_and_no_reply(vehicle_session, endpoint, vehicle_id):
    mission = FakeMission()
    with CommandServer(vehicle_session, vehicle_id, ENABLED, mission):
        accepted = run_cli(vehicle_id, "start", "--zenoh-connect", endpoint, "--arg", "altitude=3", "--arg", "tag=a b")
        refused = run_cli(vehicle_id, "resume", "--zenoh-connect", endpoint)
    silent = run_cli(vehicle_id, "land", "--zenoh-connect", endpoint, "--timeout", "0.5")
    assert accepted.returncode == 0, accepted.stderr
    assert f"{vehicle_id} start: accepted" in accepted.stdout
    assert refused.returncode == 1, refused.stderr
    assert "refused: cannot resume while exploring" in refused.stdout
    assert silent.returncode == 3 and "no reply" in silent.stderr
    assert mission.calls == [("start", {"altitude": 3, "tag": "a b"}), ("resume", {})]


def test_cli_with_a_fixed_zenoh_id_passes_the_peer_allow_list(vehicle_session, endpoint, vehicle_id):
    station = "a" + uuid.uuid4().hex[1:]  # zenoh ids have no leading zero
    options = CommandOptions(enabled=True, allowed_peers=(station,))
    with CommandServer(vehicle_session, vehicle_id, options, FakeMission()):
        known = run_cli(vehicle_id, "start", "--zenoh-connect", endpoint, "--zenoh-id", station)
        anyone = run_cli(vehicle_id, "start", "--zenoh-connect", endpoint)
    assert known.returncode == 0, known.stdout + known.stderr
    assert anyone.returncode == 1 and "allowed_peers" in anyone.stdout


def test_cli_unreachable_vehicle_and_bad_usage():
    unreachable = run_cli("uav1", "land", "--zenoh-connect", loopback_endpoint(free_port()), "--timeout", "0.5")
    bad_vehicle = run_cli("uav/1", "land")
    bad_id = run_cli("uav1", "land", "--zenoh-id", "not-hex")
    leading_zero = run_cli("uav1", "land", "--zenoh-id", "0a1b")
    assert unreachable.returncode == 3 and "no reply" in unreachable.stderr
    assert bad_vehicle.returncode == 2 and "invalid vehicle id" in bad_vehicle.stderr
    assert bad_id.returncode == 2 and "--zenoh-id" in bad_id.stderr
    assert leading_zero.returncode == 2 and "leading zero" in leading_zero.stderr


def test_reply_codec_refuses_malformed_replies():
    for payload in (b"nope", b"[]", b'{"vehicle": "a", "command": "land", "accepted": 1, "reason": ""}'):
        with pytest.raises(MalformedCommand):
            decode_reply(payload)
    vehicle, name, reply = decode_reply(b'{"vehicle": "a", "command": "land", "accepted": false, "reason": "r"}')
    assert (vehicle, name, reply) == ("a", "land", CommandReply(False, "r"))


# --- the TLS ground link config --------------------------------------------------------------------------

GROUND_LINK = REPO / "config" / "zenoh" / "ground_link_tls.json5"


def make_certificates(directory: Path) -> None:
    """A CA, the vehicle's server certificate (SAN 127.0.0.1) and two station certificates (P-256 keys)."""

    def openssl(*args: str) -> None:
        subprocess.run(["openssl", *args], cwd=directory, check=True, capture_output=True, timeout=30)

    key = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    openssl("req", "-x509", *key, "-keyout", "ca.key", "-out", "ca.pem", "-days", "2", "-subj", "/CN=test CA")
    for name, cn, san in [
        ("vehicle", "uav1.monospheres", "IP:127.0.0.1"),
        ("gcs1", "gcs1.monospheres", "DNS:gcs1.monospheres"),
        ("intruder", "intruder.monospheres", "DNS:intruder.monospheres"),
    ]:
        openssl("req", *key, "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={cn}")
        (directory / f"{name}.ext").write_text(f"subjectAltName={san}\nbasicConstraints=CA:FALSE\n")
        openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
                "-out", f"{name}.pem", "-days", "2", "-extfile", f"{name}.ext")


def station_config(directory: Path, name: str, endpoint: str) -> Path:
    path = directory / f"{name}.json5"
    tls = {
        "root_ca_certificate": str(directory / "ca.pem"),
        "connect_certificate": str(directory / f"{name}.pem"),
        "connect_private_key": str(directory / f"{name}.key"),
        "enable_mtls": True,
    }
    conf = {
        "mode": "client",
        "connect": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tls": tls}},
    }
    path.write_text(json.dumps(conf))
    return path


def test_shipped_ground_link_config_has_no_scouting_and_explicit_endpoints():
    conf = zenoh.Config.from_json5(GROUND_LINK.read_text())
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    listen = json.loads(conf.get_json("listen/endpoints"))
    assert listen and not any("0.0.0.0" in e or "[::]" in e for e in listen)
    assert json.loads(conf.get_json("access_control/enabled")) is True
    assert json.loads(conf.get_json("transport/link/tls/enable_mtls")) is True


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed (needed to make test certificates)")
def test_tls_ground_link_admits_only_the_station_certificate(tmp_path: Path, vehicle_id):
    make_certificates(tmp_path)
    tcp, tls = loopback_endpoint(free_port()), f"tls/127.0.0.1:{free_port()}"
    conf = load_config(GROUND_LINK, listen=[tcp, tls])
    for key, file in [("root_ca_certificate", "ca.pem"), ("listen_certificate", "vehicle.pem"),
                      ("listen_private_key", "vehicle.key")]:
        conf.insert_json5(f"transport/link/tls/{key}", json.dumps(str(tmp_path / file)))
    mission = FakeMission()
    with zenoh.open(conf) as session, CommandServer(session, vehicle_id, ENABLED, mission):
        station = run_cli(vehicle_id, "start", "--zenoh-config", str(station_config(tmp_path, "gcs1", tls)))
        intruder = run_cli(vehicle_id, "land", "--timeout", "1",
                           "--zenoh-config", str(station_config(tmp_path, "intruder", tls)))
        local = run_cli(vehicle_id, "pause", "--zenoh-connect", tcp)
    assert station.returncode == 0, station.stdout + station.stderr
    assert intruder.returncode == 3, intruder.stdout + intruder.stderr  # the ACL drops its query: no reply
    assert local.returncode == 0, local.stdout + local.stderr
    assert [c for c, _ in mission.calls] == ["start", "pause"]
