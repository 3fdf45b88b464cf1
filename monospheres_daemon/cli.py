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
    (("bench", "sim"), "monospheres_daemon.bench.sim", "simulator speed: simulated seconds per wall-clock second"),
    (("sitl",), "monospheres_daemon.commands.sitl", "run the PX4-like SITL vehicle (MAVLink on 127.0.0.1)"),
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="monospheres", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    top = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    groups: dict[str, argparse._SubParsersAction] = {}
    for words, module_name, help_text in COMMANDS:
        module = importlib.import_module(module_name)
        if len(words) == 1:
            sub = top.add_parser(words[0], help=help_text, description=help_text)
        else:
            if words[0] not in groups:
                group_parser = top.add_parser(words[0], help=f"{words[0]} commands")
                groups[words[0]] = group_parser.add_subparsers(dest="subcommand", required=True, metavar="SUBCOMMAND")
            sub = groups[words[0]].add_parser(words[1], help=help_text, description=help_text)
        module.add_arguments(sub)
        sub.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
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
