"""``monospheres cmd VEHICLE COMMAND``: send one ground-station command over zenoh and print the reply.

Exit code 0 when every reply accepts the command, 1 when one refuses it, 3 when nothing answers within
``--timeout`` (or the zenoh endpoint cannot be reached), 2 for usage errors.
"""

from __future__ import annotations

import argparse
import json
import re
import sys

import zenoh

from monospheres_daemon import wire
from monospheres_daemon.ground_station_commands import (
    COMMAND_NAMES,
    ArgValue,
    MalformedCommand,
    decode_reply,
    encode_request,
)
from monospheres_daemon.zenoh_config import DEFAULT_ENDPOINT, load_config, session_config

EXIT_ACCEPTED = 0
EXIT_REFUSED = 1
EXIT_USAGE = 2
EXIT_NO_REPLY = 3
_ZENOH_ID = re.compile(r"[1-9a-f][0-9a-f]{0,31}")  # zenoh refuses a leading zero


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("vehicle", metavar="VEHICLE", help="vehicle id (the daemon's monospheres/<vehicle_id>)")
    parser.add_argument("command", metavar="COMMAND", choices=COMMAND_NAMES, help=", ".join(COMMAND_NAMES))
    parser.add_argument(
        "--arg", action="append", default=[], metavar="NAME=VALUE",
        help="command argument (repeatable); VALUE is read as JSON if it parses (2.5, true, null), else a string",
    )
    parser.add_argument(
        "--zenoh-connect", default=None, metavar="ENDPOINT",
        help=f"zenoh endpoint of the vehicle (default {DEFAULT_ENDPOINT}, or the --zenoh-config file's)",
    )
    parser.add_argument(
        "--zenoh-config", default=None, metavar="FILE.json5",
        help="zenoh config of the ground link (TLS, see docs/field_deployment.md); scouting is forced off",
    )
    parser.add_argument(
        "--zenoh-id", default=None, metavar="HEX",
        help="this station's zenoh id (lowercase hex, up to 32 digits), for the vehicle's commands.allowed_peers",
    )
    parser.add_argument("--timeout", type=float, default=3.0, help="wait at most this long for the reply [s]")


def run(args: argparse.Namespace) -> int:
    try:
        key = f"{wire.keys(args.vehicle).cmd}/{args.command}"
        command_args = parse_args(args.arg)
        conf = _session_config(args)
    except ValueError as e:
        print(f"monospheres cmd: {e}", file=sys.stderr)
        return EXIT_USAGE
    if not args.timeout > 0:
        print("monospheres cmd: --timeout must be positive", file=sys.stderr)
        return EXIT_USAGE
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as e:
        print(f"no reply: cannot open a zenoh session to the vehicle: {e}", file=sys.stderr)
        return EXIT_NO_REPLY
    with session:
        querier = session.declare_querier(key, timeout=args.timeout)
        replies = querier.get(
            payload=encode_request(command_args),
            encoding="application/json",
            source_info=zenoh.SourceInfo(querier.id, 0),
        )
        return _print_replies(key, replies, args.timeout)


def parse_args(items: list[str]) -> dict[str, ArgValue]:
    """``NAME=VALUE`` strings as command arguments.

    Raises:
        ValueError: an item without ``=``, an empty name, or a VALUE that is JSON but not a scalar.
    """
    out: dict[str, ArgValue] = {}
    for item in items:
        name, sep, raw = item.partition("=")
        if not sep or not name:
            raise ValueError(f"--arg {item!r}: expected NAME=VALUE")
        try:
            value = json.loads(raw)
        except ValueError:
            value = raw
        if isinstance(value, (list, dict)):
            raise ValueError(f"--arg {item!r}: VALUE must be a string, number, boolean or null")
        out[name] = value
    return out


def _session_config(args: argparse.Namespace) -> zenoh.Config:
    connect = [args.zenoh_connect] if args.zenoh_connect else None
    if args.zenoh_config:
        conf = load_config(args.zenoh_config, listen=[], connect=connect)
    else:
        conf = session_config(mode="client", listen=(), connect=connect or [DEFAULT_ENDPOINT])
    if args.zenoh_id is not None:
        if not _ZENOH_ID.fullmatch(args.zenoh_id):
            raise ValueError(f"--zenoh-id {args.zenoh_id!r}: expected 1 to 32 lowercase hex digits, no leading zero")
        conf.insert_json5("id", json.dumps(args.zenoh_id))
    return conf


def _print_replies(key: str, replies: zenoh.Handler[zenoh.Reply], timeout: float) -> int:
    answered = refused = False
    for reply in replies:
        if reply.ok is None:
            print(f"{key}: error reply: {reply.err.payload.to_string()}")
            answered = refused = True
            continue
        try:
            vehicle, command, decision = decode_reply(reply.ok.payload.to_bytes())
        except MalformedCommand as e:
            print(f"{reply.ok.key_expr}: unreadable reply: {e}", file=sys.stderr)
            continue
        answered = True
        refused |= not decision.accepted
        verdict = "accepted" if decision.accepted else "refused"
        print(f"{vehicle} {command}: {verdict}" + (f": {decision.reason}" if decision.reason else ""))
    if not answered:
        print(f"no reply from {key} within {timeout:g} s", file=sys.stderr)
        return EXIT_NO_REPLY
    return EXIT_REFUSED if refused else EXIT_ACCEPTED
