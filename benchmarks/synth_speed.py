"""Speed of the simulator: wall and CPU time of whole simulations (map + mission written).

Cases: the issue's target (200 frames of 640x480: --frames 100 = 100 map + 100 mission),
the tests' size (20 + 20 frames of 320x240) and, with --long, 200 + 200 frames of 640x480.
Prints one line per case and saves benchmarks/results/synth_speed.json. The machine is shared:
the load average at the start of each case is recorded; CPU time is the steadier figure.

    python benchmarks/synth_speed.py [--envs underwater,indoor] [--long]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from logproc.provenance import versions
from logproc.synth.mission import SynthConfig, simulate


def run_case(cfg: SynthConfig) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="synth_speed_") as tmp:
        load = os.getloadavg()[0]
        wall0, cpu0 = time.perf_counter(), time.process_time()
        out = simulate(cfg, tmp, overwrite=True)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        size = sum(p.stat().st_size for p in Path(tmp).rglob("*") if p.is_file())
    frames = len(out.map_gt) + len(out.mission_gt)
    return {
        "env": cfg.env,
        "size": f"{cfg.width}x{cfg.height}",
        "frames_per_pass": cfg.frames,
        "frames_total": frames,
        "format": cfg.fmt,
        "wall_s": round(wall, 2),
        "cpu_s": round(cpu, 2),
        "frames_per_s_wall": round(frames / wall, 2),
        "output_mb": round(size / 1e6, 2),
        "load_avg_1min_at_start": round(load, 2),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="underwater")
    parser.add_argument("--long", action="store_true", help="also 200 + 200 frames of 640x480")
    parser.add_argument(
        "--out", default=str(Path(__file__).parent / "results" / "synth_speed.json")
    )
    args = parser.parse_args(argv)
    # Compile (or load) the numba kernels outside the timings.
    with tempfile.TemporaryDirectory() as tmp:
        simulate(SynthConfig(frames=2, width=64, height=48), tmp)
    cases = []
    for env in args.envs.split(","):
        cases.append(SynthConfig(env=env, frames=20, width=320, height=240, seed=1))
        cases.append(SynthConfig(env=env, frames=100, width=640, height=480, seed=1))
        if args.long:
            cases.append(SynthConfig(env=env, frames=200, width=640, height=480, seed=1))
    results = []
    for cfg in cases:
        r = run_case(cfg)
        results.append(r)
        print(
            f"{r['env']:10s} {r['size']:8s} {r['frames_per_pass']:4d} + {r['frames_per_pass']:<4d} frames: "
            f"wall {r['wall_s']:6.1f} s, cpu {r['cpu_s']:6.1f} s, {r['frames_per_s_wall']:5.1f} frames/s, "
            f"{r['output_mb']:.1f} MB (load {r['load_avg_1min_at_start']:.1f} on {os.cpu_count()} cores)"
        )
    record = {
        "benchmark": "synth_speed",
        "command": "python benchmarks/synth_speed.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "versions": versions(),
        "results": results,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(record, indent=2) + "\n")
    print(f"saved {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
