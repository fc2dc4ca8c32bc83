"""Peak memory and seconds per frame of `logproc localize` as the mission grows.

Simulates one site whose mission loops over the surveyed block for k*N frames, localizes its
first N frames and all of it against the same map, each in a child process, and prints peak
RSS (from wait4), frames localized and per-stage seconds per frame, measured in one run:

    python benchmarks/localize_memory.py --frames 40 --factor 4 --size 320x240

Results go to benchmarks/results/localize_memory.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results" / "localize_memory.json"


def child_peak(cmd: list[str]) -> tuple[float, float]:
    """Run a command; (peak RSS MiB, wall seconds)."""
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    if status != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}: {proc.stderr.read().decode()[-2000:] if proc.stderr else ''}")
    return usage.ru_maxrss / 1024.0, time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40, help="frames of the short mission (and of the survey)")
    parser.add_argument("--factor", type=int, default=4, help="the long mission has factor x frames")
    parser.add_argument("--size", default="320x240")
    parser.add_argument("--recipe", default="default")
    parser.add_argument("--work-dir", type=Path, default=Path("benchmarks/results/tmp/localize_memory"))
    args = parser.parse_args()
    from logproc.eval.sources import load_estimate
    from logproc.io import open_recording
    from logproc.records import LocalizationStatus
    from logproc.synth.mission import SynthConfig, simulate

    width, height = (int(v) for v in args.size.split("x"))
    work: Path = args.work_dir
    exe = [sys.executable, "-m", "logproc"]
    rows = []
    map_dir = work / "map"
    # One site and survey; the mission loops over the surveyed block factor x as long. The
    # short mission is its first frames (--time-range): same map, same ground, same frames.
    long = args.frames * args.factor
    sim = simulate(SynthConfig(env="underwater", frames=args.frames, mission_frames=long, width=width, height=height, seed=11),
                   work / "sim", quiet=True)
    subprocess.run([*exe, "map", str(sim.map_path), "-o", str(map_dir), "--recipe", args.recipe, "-q"], check=True)
    stamps = [s.stamp_ns for s in sim.mission_gt]
    for n in (args.frames, long):
        out = work / f"out{n}.mcap"
        end_ns = stamps[n - 1] + (stamps[1] - stamps[0]) // 2
        span = ["--time-range", f"{stamps[0] / 1e9:.9f}", f"{end_ns / 1e9:.9f}"] if n < long else []
        peak, wall = child_peak([*exe, "localize", str(sim.mission_path), "--map", str(map_dir), "-o", str(out),
                                 "--recipe", args.recipe, "-q", "--overwrite", *span])
        with open_recording(out) as rec:
            meta = rec.metadata().get("logproc.timings", {})
        results = load_estimate(out).results or []
        localized = sum(r.status is not LocalizationStatus.FAILED for r in results)
        per_frame = {k[: -len("_s_per_frame")]: float(v) for k, v in meta.items() if k.endswith("_s_per_frame")}
        rows.append({"mission_frames": n, "frames_out": len(results), "localized": localized, "peak_rss_mib": round(peak, 1),
                     "wall_s": round(wall, 1), "seconds_per_frame": per_frame})
        print(f"mission {n:5d} frames: {localized}/{len(results)} localized, peak RSS {peak:7.1f} MiB, wall {wall:6.1f} s, "
              f"s/frame {sum(per_frame.values()):.3f} ({', '.join(f'{k} {v:.3f}' for k, v in per_frame.items())})")
    ratio = rows[1]["peak_rss_mib"] / rows[0]["peak_rss_mib"]
    print(f"peak RSS ratio long/short: {ratio:.3f} for {args.factor}x the frames")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"rows": rows, "peak_ratio": ratio, "args": {k: str(v) for k, v in vars(args).items()},
                                   "load_average_at_end": os.getloadavg()}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
