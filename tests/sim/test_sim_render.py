import argparse
import json
from pathlib import Path

from monospheres_daemon.bench import sim as bench_sim
from monospheres_daemon.commands import sim_render


def _args(module, argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    return parser.parse_args(argv)


def test_render_writes_png(tmp_path: Path):
    out = tmp_path / "room.png"
    assert sim_render.run(_args(sim_render, ["small_room", "-o", str(out), "--dpi", "40"])) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bench_sim_writes_json(tmp_path: Path):
    out = tmp_path / "bench.json"
    args = _args(bench_sim, ["--worlds", "small_field", "--duration", "2", "--out", str(out)])
    assert bench_sim.run(args) == 0
    result = json.loads(out.read_text())["results"][0]
    assert result["world"] == "small_field" and result["frames"] in (40, 41)  # 20 Hz over 2 s
    assert result["realtime_factor"] > 0.0 and result["energy_wh"] > 0.0
