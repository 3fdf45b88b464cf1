"""``monospheres sim render WORLD -o world.png``: draw a world file or a procedural world."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("world", help="world name (config/worlds/<name>.yaml), world file path, or KIND:SEED "
                                      "for a procedural world (e.g. earthquake:3)")
    parser.add_argument("-o", "--output", type=Path, default=Path("world.png"), help="image file to write")
    parser.add_argument("--dpi", type=int, default=110, help="image resolution")


def run(args: argparse.Namespace) -> int:
    from monospheres_daemon.sim.render import render_world
    from monospheres_daemon.sim.world import load_world
    from monospheres_daemon.sim.worlds import GENERATORS, generate_world

    kind, _, seed = str(args.world).partition(":")
    if seed and kind in GENERATORS:
        if not seed.isdigit():
            print(f"monospheres sim render: seed must be a non-negative integer, got {seed!r}")
            return 2
        world = generate_world(kind, int(seed))
    else:
        world = load_world(args.world)
    fig = render_world(world)
    fig.savefig(args.output, dpi=args.dpi)
    print(f"wrote {args.output} ({world.name}: {len(world.mesh.faces)} faces)")
    return 0
