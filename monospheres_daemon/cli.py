"""The ``monospheres`` command line: one sub-command per job, each in its own module.

Each command module exposes ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from monospheres_daemon.options import ConfigError

#: (command words, module, help). Grouped commands share their first word ("bench mapping").
COMMANDS: list[tuple[tuple[str, ...], str, str]] = [
    (("vio", "openvins"), "vio_adapters.openvins", "OpenVINS topics via zenoh-bridge-ros2dds -> VIO messages"),
    (("replay",), "monospheres_daemon.commands.replay", "publish the OpenVINS topics of a ROS 1/2 bag as VIO messages"),
    (("bench", "openvins"), "monospheres_daemon.bench.openvins", "time the OpenVINS adapter per frame (300 points)"),
    (("cmd",), "monospheres_daemon.commands.cmd", "send one ground-station command and print the reply"),
    (("bench", "mapping"), "monospheres_daemon.bench.mapping", "time the sphere-map update on a synthetic flight"),
    (("bench", "planning"), "monospheres_daemon.bench.planning", "time exploration planning on a synthetic maze map"),
    (("sim", "render"), "monospheres_daemon.commands.sim_render", "draw a simulated world (top-down and oblique)"),
    (("bench", "explore"), "monospheres_daemon.bench.explore", "one lockstep exploration run with report"),
    (("bench", "viewpoint-clearance"), "monospheres_daemon.bench.viewpoint_clearance",
     "how near sampled viewpoints lie to the true surfaces, per viewpoint margin"),
    (("bench", "sim"), "monospheres_daemon.bench.sim", "simulator speed: simulated seconds per wall-clock second"),
    (("sitl",), "monospheres_daemon.commands.sitl", "run the PX4-like SITL vehicle (MAVLink on 127.0.0.1)"),
    (("run",), "monospheres_daemon.commands.run", "run the autonomy daemon"),
    (("vio", "sim"), "vio_adapters.sim", "simulated VIO from a SITL vehicle's true pose"),
    (("sim",), "monospheres_daemon.commands.sim",
     "closed-loop exploration in SITL: SITL vehicle + simulated VIO + daemon, then a report"),
    (("bench", "daemon"), "monospheres_daemon.bench.daemon",
     "SITL exploration: setpoint period, VIO-to-map latency, memory and CPU of the daemon"),
]


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; only the modules of the command named in ``argv`` are imported (all when ``None``)."""
    words_given = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")]
    parser = argparse.ArgumentParser(prog="monospheres", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    top = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    # A word that is a command by itself ("sim") may also lead a group ("sim render"): its subcommands are optional.
    standalone = {words[0]: help_text for words, _, help_text in COMMANDS if len(words) == 1}
    firsts: dict[str, argparse.ArgumentParser] = {}
    groups: dict[str, argparse._SubParsersAction] = {}
    for words, module_name, help_text in COMMANDS:
        if words[0] not in firsts:
            first_help = standalone.get(words[0], f"{words[0]} commands")
            firsts[words[0]] = top.add_parser(words[0], help=first_help, description=first_help)
        if len(words) == 1:
            sub = firsts[words[0]]
        else:
            if words[0] not in groups:
                groups[words[0]] = firsts[words[0]].add_subparsers(
                    dest="subcommand", required=words[0] not in standalone, metavar="SUBCOMMAND"
                )
            sub = groups[words[0]].add_parser(words[1], help=help_text, description=help_text)
        if tuple(words_given[: len(words)]) == words:
            module = importlib.import_module(module_name)
            module.add_arguments(sub)
            sub.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser(argv).parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args._run(args) or 0)
    except ConfigError as e:
        print(f"monospheres: configuration error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
