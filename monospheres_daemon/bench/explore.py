"""``monospheres bench explore``: one lockstep exploration run, with a progress bar, written to a directory.

Writes ``DIR/run.json`` (explored area and volume over time, ``explored_area_m2``, ``explored_volume_m3``,
``collided``, ``sim_seconds``, ``wall_seconds``, ``path_length_m``, per-stage compute times) and the
pictures ``map_topdown.png`` and ``explored_area.png``. ``--no-fff``, ``--no-dbof``, ``--no-ovde`` and
``--no-vpb`` switch off the paper's components for ablations.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from threadpoolctl import threadpool_limits
from tqdm import tqdm

from monospheres_daemon.config import load_settings
from monospheres_daemon.sim.lockstep import Ablations, LockstepLoop
from monospheres_daemon.sim.run_report import write_report
from monospheres_daemon.sim.world import load_world


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--world", default=None, help="world name or file (default: sim.world from the config)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the world's landmarks, noise and sampling")
    parser.add_argument("--duration", type=float, default=1200.0, help="time limit in simulated seconds")
    parser.add_argument("--out", type=Path, default=Path("out/explore"), help="output directory")
    parser.add_argument("--config", type=Path, default=None, help="user config overlaid on config/default.yaml")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    for name, what in (("fff", "forward-facing flight"), ("dbof", "distance-based obstacle filtering"),
                       ("ovde", "open-area virtual depth"), ("vpb", "viewpoint blocking")):
        parser.add_argument(f"--no-{name}", action="store_true", help=f"ablation: no {what}")


def run(args: argparse.Namespace) -> int:
    settings = load_settings(args.config)
    world = load_world(args.world or settings.sim.world)
    ablations = Ablations(no_fff=args.no_fff, no_dbof=args.no_dbof, no_ovde=args.no_ovde, no_vpb=args.no_vpb)
    loop = LockstepLoop(settings, world, args.seed, ablations)
    bar = tqdm(total=round(args.duration), unit="sim s", disable=args.no_progress, dynamic_ncols=True,
               desc=f"{world.name} {ablations.label} seed {args.seed}")

    def progress(t: float, area: float) -> None:
        bar.update(round(t) - bar.n)
        bar.set_postfix_str(f"A={area:.0f} m2")

    with threadpool_limits(1):
        result = loop.run(args.duration, progress)
    bar.close()
    summary = result.summary()
    paths = write_report(args.out, summary, result.snapshot, result.trajectory, result.visited, result.blocked,
                         world)
    print(f"{world.name} [{ablations.label}, seed {args.seed}]: A = {result.explored_area_m2:.0f} m2, "
          f"V = {result.explored_volume_m3:.0f} m3, collided = {result.collided}, end: {result.end_reason}, "
          f"{result.sim_seconds:.0f} sim s in {result.wall_seconds:.0f} wall s "
          f"({summary['realtime_factor']:.1f}x)")
    for p in paths:
        print(f"  wrote {p}")
    return 0
