"""``monospheres bench daemon``: the daemon in a SITL exploration, measured from outside.

    monospheres bench daemon [--world small_field] [--duration 60] [--out bench_daemon.json]

Runs the SITL stack (:mod:`monospheres_daemon.sitl_stack`) with the SITL vehicle replaced by
:mod:`monospheres_daemon.bench.setpoint_probe`, lets the daemon explore for ``--duration`` seconds and measures,
over the exploring phase only:

- ``setpoint_period_ms``: gaps between SET_POSITION_TARGET_LOCAL_NED arrivals at the SITL vehicle (p50, p99, max);
- ``vio_to_map_latency_ms``: from a VIO frame's arrival at an observer on zenoh to the arrival of the first map
  telemetry stamped with that frame (mapping worker + daemon + telemetry; the map telemetry rate is raised to
  ``--map-rate`` for this, so up to one telemetry period is included);
- ``rss_mb_max``: the largest resident memory of the daemon and its workers together (psutil, sampled at 2 Hz);
- ``cpu_percent``: mean CPU per process (100 = one core) for the daemon, each worker, the VIO adapter and the SITL.

Targets: setpoint p99 <= 30 ms at 50 Hz, RSS <= 400 MB.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import psutil

from monospheres_daemon.sim.run_report import write_json
from monospheres_daemon.sitl_stack import SitlStack, StackSpec, TelemetryMonitor

SAMPLE_PERIOD = 0.5
_WORKER_LABELS = ("daemon_worker_mapping", "daemon_worker_exploration")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--world", default="small_field", help="world name or file")
    parser.add_argument("--duration", type=float, default=60.0, help="exploring time measured [s]")
    parser.add_argument("--seed", type=int, default=0, help="simulation and planning seed")
    parser.add_argument("--map-rate", type=float, default=10.0, help="map telemetry rate during the bench [Hz]")
    parser.add_argument("--out", type=Path, help="write the results as JSON")
    parser.add_argument("--run-dir", type=Path, help="keep the logs and configs here (default: a temporary dir)")


def percentiles(values_ms: np.ndarray, *qs: float) -> dict[str, float]:
    """``{"p50": ..., "max": ...}`` of ``values_ms`` (NaN when empty)."""
    out: dict[str, float] = {}
    for q in qs:
        out[f"p{q:g}"] = float(np.percentile(values_ms, q)) if len(values_ms) else math.nan
    out["max"] = float(values_ms.max()) if len(values_ms) else math.nan
    return out


def setpoint_periods_ms(arrivals: np.ndarray, start: float, end: float) -> np.ndarray:
    """Gaps (ms) between consecutive arrivals inside ``[start, end]`` (local monotonic s)."""
    a = np.sort(arrivals[(arrivals >= start) & (arrivals <= end)])
    return np.diff(a) * 1e3


def map_latencies_ms(frame_arrivals: dict[float, float], maps: list[tuple[float, float]]) -> np.ndarray:
    """Latency (ms) of each map snapshot ``(received_at, stamp)`` after its frame's arrival; one per stamp."""
    seen: set[float] = set()
    out = []
    for received_at, stamp in maps:
        if stamp in seen or stamp not in frame_arrivals:
            continue
        seen.add(stamp)
        out.append((received_at - frame_arrivals[stamp]) * 1e3)
    return np.asarray(out)


class ProcessSampler:
    """CPU and RSS of named processes and the daemon's workers, sampled by the caller."""

    def __init__(self, roots: dict[str, int], tree_root: str) -> None:
        self.procs = {name: psutil.Process(pid) for name, pid in roots.items()}
        self.tree_root = tree_root
        self.cpu_seconds: dict[str, float] = {}
        self.rss_max_mb = 0.0
        self._start_cpu: dict[int, float] = {}
        self._names: dict[int, str] = {}
        self._t0 = time.monotonic()

    def _tree(self) -> dict[str, psutil.Process]:
        out = dict(self.procs)
        with contextlib.suppress(psutil.Error):
            children = sorted(self.procs[self.tree_root].children(recursive=True),
                              key=lambda p: (p.create_time(), p.pid))
            workers = []
            for child in children:
                if "resource_tracker" in " ".join(child.cmdline()):
                    out["daemon_resource_tracker"] = child
                else:
                    workers.append(child)
            # The daemon spawns the mapping worker first, then the exploration worker (restarts come later).
            for i, child in enumerate(workers):
                out[_WORKER_LABELS[i] if i < len(_WORKER_LABELS) else f"daemon_child_{child.pid}"] = child
        return out

    def sample(self) -> None:
        rss = 0.0
        for name, p in self._tree().items():
            with contextlib.suppress(psutil.Error):
                t = p.cpu_times()
                cpu = t.user + t.system
                self._start_cpu.setdefault(p.pid, cpu)
                self._names[p.pid] = name
                self.cpu_seconds[name] = cpu - self._start_cpu[p.pid]
                if name == self.tree_root or name.startswith("daemon_"):
                    rss += p.memory_info().rss / 2**20
        self.rss_max_mb = max(self.rss_max_mb, rss)

    def cpu_percent(self) -> dict[str, float]:
        elapsed = max(time.monotonic() - self._t0, 1e-9)
        return {name: 100.0 * s / elapsed for name, s in sorted(self.cpu_seconds.items())}


def measure(run_dir: Path, args: argparse.Namespace) -> dict[str, Any]:
    arrivals_path = run_dir / "setpoint_arrivals.npy"
    overrides = {"daemon": {"telemetry": {"map_rate": args.map_rate}},
                 "exploration": {"cycle": {"done_confirmations": 1000}}}
    spec = StackSpec(world=args.world, out_dir=run_dir, seed=args.seed, mission_time_limit=args.duration + 600.0,
                     overrides=overrides,
                     sitl_command=(sys.executable, "-m", "monospheres_daemon.bench.setpoint_probe",
                                   "--arrivals", str(arrivals_path)))
    maps: list[tuple[float, float]] = []
    with SitlStack(spec) as stack:
        stack.start()
        monitor = TelemetryMonitor(stack.zenoh_endpoints(), spec.vehicle_id, watch_vio=True,
                                   on_map=lambda m: maps.append((time.monotonic(), m.stamp)))
        try:
            if not monitor.wait_for(lambda: monitor.mission_state() == "exploring", 120.0):
                raise RuntimeError(f"the daemon did not start exploring (state {monitor.mission_state()}):\n"
                                   f"{stack.group.children['daemon'].log_tail()}")
            start = time.monotonic()
            pids = {name: stack.group.children[name].pid for name in ("daemon", "vio", "sitl")}
            sampler = ProcessSampler(pids, "daemon")
            states = []
            while time.monotonic() - start < args.duration and stack.alive("daemon"):
                sampler.sample()
                states.append(monitor.mission_state())
                time.sleep(SAMPLE_PERIOD)
            sampler.sample()
            end = time.monotonic()
            state = monitor.state()
            frame_arrivals = dict(monitor.frame_arrivals)
        finally:
            stack.stop()
            monitor.close()
    arrivals = np.load(arrivals_path) if arrivals_path.exists() else np.zeros(0)
    periods = setpoint_periods_ms(arrivals, start, end)
    latencies = map_latencies_ms(frame_arrivals, [m for m in maps if start <= m[0] <= end])
    return {
        "world": args.world,
        "duration_s": end - start,
        "setpoint_count": len(periods) + 1 if len(periods) else 0,
        "setpoint_rate_hz": len(periods) / (end - start) if len(periods) else 0.0,
        "setpoint_period_ms": percentiles(periods, 50, 99),
        "vio_to_map_latency_ms": {k: v for k, v in percentiles(latencies, 50, 99).items()},
        "map_snapshots_measured": len(latencies),
        "rss_mb_max": sampler.rss_max_mb,
        "cpu_percent": sampler.cpu_percent(),
        "states_seen": sorted(set(states)),
        "daemon_counters": dict(state.counters) if state is not None else {},
        "targets": {"setpoint_period_p99_ms": 30.0, "rss_mb_max": 400.0},
    }


def run(args: argparse.Namespace) -> int:
    if not args.duration > 0:
        print("monospheres bench daemon: --duration must be positive", file=sys.stderr)
        return 2
    if args.run_dir is not None:
        result = measure(args.run_dir, args)
    else:
        with tempfile.TemporaryDirectory(prefix="bench-daemon-") as tmp:
            result = measure(Path(tmp), args)
    sp, lat = result["setpoint_period_ms"], result["vio_to_map_latency_ms"]
    print(f"{result['world']}, {result['duration_s']:.0f} s exploring, states {result['states_seen']}")
    print(f"setpoint period at the SITL vehicle: p50 {sp['p50']:.1f} ms, p99 {sp['p99']:.1f} ms, "
          f"max {sp['max']:.1f} ms ({result['setpoint_rate_hz']:.1f} Hz)")
    print(f"VIO frame -> map telemetry: p50 {lat['p50']:.0f} ms, p99 {lat['p99']:.0f} ms "
          f"({result['map_snapshots_measured']} snapshots)")
    print(f"daemon + workers RSS max {result['rss_mb_max']:.0f} MB")
    print("CPU [% of one core]: " + ", ".join(f"{k} {v:.0f}" for k, v in result["cpu_percent"].items()))
    if args.out is not None:
        write_json(args.out, result)
        print(f"wrote {args.out}")
    return 0
