"""Ground-station commands as zenoh queryables under ``monospheres/<vehicle_id>/cmd/<command>``.

A ground station sends one query per command (payload: empty, or a JSON object
``{"version": 1, "args": {...}}``) and gets exactly one reply, a JSON object
``{"vehicle": ..., "command": ..., "accepted": true|false, "reason": "..."}``. Every query gets an answer,
including refusals for commands that are disabled, not allowed, unknown or malformed, so a ground station is
never left waiting. Whether a well-formed, allowed command is accepted is the daemon's decision, made by the
handler given to :class:`CommandServer` (the mission state machine).

Zenoh calls queryables on its own threads; :class:`AsyncioCommandBridge` runs a handler on the daemon's
asyncio loop and waits for its answer with a bounded timeout.

``allowed_peers`` compares the zenoh id the querier puts in the query's source info (zenoh 1.x sends it only
when the querier sets ``source_info``, as ``monospheres cmd`` does). A zenoh id is self-declared, so this is
a guard against mistakes, not authentication: use zenoh access control with mutual TLS on the radio link
(docs/field_deployment.md).
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, get_args

from monospheres_daemon import wire
from monospheres_daemon.options import option

if TYPE_CHECKING:
    import asyncio

    import zenoh

log = logging.getLogger(__name__)

CommandName = Literal["start", "pause", "resume", "return_home", "land", "abort"]
#: Every command the daemon serves, in the order a flight uses them.
COMMAND_NAMES: tuple[str, ...] = get_args(CommandName)
REQUEST_VERSION = 1
#: Larger request payloads are refused unread [bytes].
MAX_REQUEST_BYTES = 4096
DISABLED_REASON = "commands disabled in config"

ArgValue = str | int | float | bool | None


@dataclass(frozen=True)
class CommandOptions:
    """Which ground-station commands the daemon serves, and to whom."""

    enabled: bool = option(False, doc="serve ground-station commands (off: every command is refused)")
    allowed_commands: tuple[CommandName, ...] = option(COMMAND_NAMES, doc="commands served; others are refused")
    allowed_peers: tuple[str, ...] = option(
        (), doc="zenoh ids (hex) allowed to send commands; empty: any peer the zenoh link admits"
    )
    handler_timeout: float = option(2.0, lo=0.05, hi=30.0, unit="s", doc="longest wait for the daemon's answer")


@dataclass(frozen=True)
class CommandReply:
    """The daemon's answer to one command; ``reason`` says why (mandatory when refused)."""

    accepted: bool
    reason: str = ""


#: Decides one command; called on a zenoh thread, so it must be thread-safe (see :class:`AsyncioCommandBridge`).
CommandHandler = Callable[[str, Mapping[str, ArgValue]], CommandReply]


class MalformedCommand(ValueError):
    """A request or reply payload that does not follow the command protocol."""


def encode_request(args: Mapping[str, ArgValue] | None = None) -> bytes:
    """The query payload carrying ``args``."""
    return json.dumps({"version": REQUEST_VERSION, "args": dict(args or {})}, allow_nan=False).encode()


def decode_request(payload: bytes) -> dict[str, ArgValue]:
    """The command arguments in a query payload (empty payload: no arguments).

    Raises:
        MalformedCommand: oversized, not UTF-8 JSON, not an object, unknown fields, wrong version, or an
            argument that is not a string, a finite number, a boolean or null.
    """
    if len(payload) > MAX_REQUEST_BYTES:
        raise MalformedCommand(f"payload of {len(payload)} bytes exceeds {MAX_REQUEST_BYTES}")
    if not payload.strip():
        return {}
    try:
        data = json.loads(payload.decode("utf-8"), parse_constant=_refuse_constant)
    except (UnicodeDecodeError, ValueError) as e:
        raise MalformedCommand(f"payload is not JSON: {e}") from e
    if not isinstance(data, dict):
        raise MalformedCommand(f"payload must be a JSON object, got {type(data).__name__}")
    unknown = sorted(set(data) - {"version", "args"})
    if unknown:
        raise MalformedCommand(f"unknown fields {unknown} (known: args, version)")
    version = data.get("version", REQUEST_VERSION)
    if isinstance(version, bool) or version != REQUEST_VERSION:
        raise MalformedCommand(f"version must be {REQUEST_VERSION}, got {version!r}")
    args = data.get("args", {})
    if not isinstance(args, dict):
        raise MalformedCommand(f"args must be a JSON object, got {type(args).__name__}")
    for name, value in args.items():
        if not name:
            raise MalformedCommand("argument names must not be empty")
        if not (value is None or isinstance(value, (str, bool, int, float))):
            raise MalformedCommand(f"argument {name!r} must be a string, number, boolean or null")
        if isinstance(value, float) and not math.isfinite(value):
            raise MalformedCommand(f"argument {name!r} must be finite")
    return args


def encode_reply(vehicle_id: str, command: str, reply: CommandReply) -> bytes:
    """The reply payload."""
    body = {"vehicle": vehicle_id, "command": command, "accepted": reply.accepted, "reason": reply.reason}
    return json.dumps(body).encode()


def decode_reply(payload: bytes) -> tuple[str, str, CommandReply]:
    """``(vehicle, command, reply)`` from a reply payload.

    Raises:
        MalformedCommand: not a JSON object with string ``vehicle``, ``command``, ``reason`` and a boolean
            ``accepted``.
    """
    try:
        data = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as e:
        raise MalformedCommand(f"reply is not JSON: {e}") from e
    if not isinstance(data, dict):
        raise MalformedCommand("reply must be a JSON object")
    vehicle, command, accepted, reason = (data.get(k) for k in ("vehicle", "command", "accepted", "reason"))
    if not (isinstance(vehicle, str) and isinstance(command, str) and isinstance(reason, str)):
        raise MalformedCommand("reply needs string fields vehicle, command and reason")
    if not isinstance(accepted, bool):
        raise MalformedCommand("reply field accepted must be a boolean")
    return vehicle, command, CommandReply(accepted, reason)


def access_refusal(options: CommandOptions, command: str, peer: str | None) -> str | None:
    """Why the config refuses ``command`` from zenoh id ``peer`` (None: no source info), or None if it may run."""
    if not options.enabled:
        return DISABLED_REASON
    if options.allowed_peers:
        if peer is None:
            return "the query carries no source info, and commands.allowed_peers requires the sender's zenoh id"
        if peer.lower() not in {p.lower() for p in options.allowed_peers}:
            return f"peer {peer} is not in commands.allowed_peers"
    if command not in COMMAND_NAMES:
        return f"unknown command {command!r} (known: {', '.join(COMMAND_NAMES)})"
    if command not in options.allowed_commands:
        return f"command {command!r} is not in commands.allowed_commands"
    return None


class AsyncioCommandBridge:
    """A thread-safe :data:`CommandHandler` that runs ``handler`` on ``loop`` and waits for its answer.

    ``handler`` is a plain function called on the loop thread; it decides at once (a state-machine
    transition) and leaves the flying to the daemon's tasks. If the loop does not start the call within
    ``timeout_s`` the command is withdrawn and refused, so it never runs late; if the handler was started
    but has not returned within a further ``timeout_s``, the refusal says its outcome is unknown.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, handler: CommandHandler, timeout_s: float) -> None:
        self._loop = loop
        self._handler = handler
        self._timeout_s = timeout_s

    def __call__(self, command: str, args: Mapping[str, ArgValue]) -> CommandReply:
        call = _PendingCall(self._handler, command, args)
        try:
            self._loop.call_soon_threadsafe(call.run)
        except RuntimeError:
            return CommandReply(False, "the daemon's event loop is not running")
        return call.wait(self._timeout_s)


class _PendingCall:
    """One handler call handed from a zenoh thread to the loop thread."""

    def __init__(self, handler: CommandHandler, command: str, args: Mapping[str, ArgValue]) -> None:
        self._handler = handler
        self._command = command
        self._args = args
        self._lock = threading.Lock()
        self._started = False
        self._withdrawn = False
        self._done = threading.Event()
        self._reply = CommandReply(False, "no answer")

    def run(self) -> None:
        with self._lock:
            if self._withdrawn:
                return
            self._started = True
        try:
            reply = self._handler(self._command, self._args)
            if not isinstance(reply, CommandReply):
                raise TypeError(f"handler returned {type(reply).__name__}, not CommandReply")
            self._reply = reply
        except Exception as e:
            log.exception("command handler failed on %r", self._command)
            self._reply = CommandReply(False, f"command handler failed: {type(e).__name__}: {e}")
        finally:
            self._done.set()

    def wait(self, timeout_s: float) -> CommandReply:
        if self._done.wait(timeout_s):
            return self._reply
        with self._lock:
            if not self._started:
                self._withdrawn = True
                return CommandReply(False, f"the daemon did not take the command within {timeout_s:g} s; not executed")
        if self._done.wait(timeout_s):
            return self._reply
        return CommandReply(False, f"the command handler is still running after {2 * timeout_s:g} s; outcome unknown")


class CommandServer:
    """Serves ``monospheres/<vehicle_id>/cmd/*`` on an open zenoh session until :meth:`close`.

    Every query is answered: refused by the config (:func:`access_refusal`), refused as malformed
    (:func:`decode_request`), or decided by ``handler``. A query whose last key chunk is a wildcard gets a
    zenoh error reply. ``counts`` holds accepted/refused/malformed totals for telemetry.
    """

    def __init__(
        self,
        session: zenoh.Session,
        vehicle_id: str,
        options: CommandOptions,
        handler: CommandHandler,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.vehicle_id = vehicle_id
        self.options = options
        self._prefix = wire.keys(vehicle_id).cmd
        self._handler = handler
        self._clock = clock
        self._drops = wire.DropCounter(log)
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {"accepted": 0, "refused": 0, "malformed": 0}
        self._queryable = session.declare_queryable(f"{self._prefix}/*", self._on_query)

    def key(self, command: str) -> str:
        """The key expression of ``command`` for this vehicle."""
        return f"{self._prefix}/{command}"

    def close(self) -> None:
        """Undeclare the queryable."""
        self._queryable.undeclare()

    def __enter__(self) -> CommandServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            command = str(query.key_expr).rsplit("/", 1)[-1]
            if "*" in command or "$" in command:
                self._drops.drop(self._prefix, "wildcard", str(query.key_expr), self._clock())
                query.reply_err(json.dumps({"reason": f"name one command ({', '.join(COMMAND_NAMES)})"}))
                return
            reply = self._decide(command, query)
            query.reply(self.key(command), encode_reply(self.vehicle_id, command, reply), encoding="application/json")
        except Exception:
            log.exception("failed to answer command query on %s", query.key_expr)
        finally:
            query.drop()

    def _decide(self, command: str, query: zenoh.Query) -> CommandReply:
        refusal = access_refusal(self.options, command, _source_zid(query))
        if refusal is None and str(query.parameters):
            refusal = "selector parameters are not supported; send arguments in the JSON payload"
        if refusal is not None:
            self._count("refused")
            log.info("refused %s: %s", command, refusal)
            return CommandReply(False, refusal)
        try:
            args = decode_request(query.payload.to_bytes() if query.payload is not None else b"")
        except MalformedCommand as e:
            self._count("malformed")
            self._drops.drop(self.key(command), "malformed", str(e), self._clock())
            return CommandReply(False, f"malformed command: {e}")
        try:
            reply = self._handler(command, args)
        except Exception as e:
            log.exception("command handler failed on %r", command)
            reply = CommandReply(False, f"command handler failed: {type(e).__name__}: {e}")
        self._count("accepted" if reply.accepted else "refused")
        log.info("%s %s: %s", command, "accepted" if reply.accepted else "refused", reply.reason)
        return reply

    def _count(self, outcome: str) -> None:
        with self._lock:
            self.counts[outcome] += 1


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"{name} is not allowed")


def _source_zid(query: zenoh.Query) -> str | None:
    """The querier's zenoh id from the query's (unstable-API) source info, or None."""
    try:
        info = query.source_info
    except Exception:
        return None
    return None if info is None else str(info.source_id.zid)
