"""Wall time of a campaign of N simulated missions: local executor vs Ray on this machine,
and the per-mission overhead Ray adds, all measured in one run.

Runs, each into a fresh output folder, against one map built beforehand (not timed):
  local          the local executor (in-process, one mission after the other, 1 torch thread)
  ray-1cpu       Ray with a 1-CPU local instance: tasks run one at a time like local, so
                 (ray-1cpu - local) / N is what Ray adds per mission (scheduling, shipping the
                 job, a worker's first import of torch, building the localizer from parts)
  ray-Ncpu       Ray with --cpus CPUs: missions in parallel
  long mission   one mission of --long-frames frames, whole (local) vs chunked on Ray
                 (--chunk-frames, --cpus CPUs): the chunked path's speed-up for one long mission
Ray's start-up (``ray.init``) is timed apart. Every run checks that its poses equal the local
run's. The machine is shared: the 1-minute load average at the start of each run is recorded.

    python benchmarks/batch_ray.py [--missions 4] [--frames 12] [--cpus 2] [--long-frames 24]

Prints one line per run; saves benchmarks/results/batch_ray.json.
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

import numpy as np

from logproc.batch import load_campaign, run_campaign
from logproc.batch.mission import torch_threads
from logproc.io import read_results
from logproc.mapping.build import build_map
from logproc.provenance import versions
from logproc.recipes import load_recipe
from logproc.synth.mission import SynthConfig, simulate

# The pipeline tests' size of recipe (512 keypoints at 320 px). The refinement's bundle
# adjustment is off: pycolmap aborts on one-observation tracks on such small maps.
RECIPE = """\
extends = "default"
name = "batch-bench"
[features]
max_keypoints = 512
resize_max = 320
[map]
neighbours = 6
covisible_pairs = 2
[retrieval]
top_k = 4
num_clusters = 16
[global_match]
min_inliers = 30
[refine]
bundle_adjust = false
"""


def _campaign(path: Path, recipe: Path, map_dir: Path, out: Path, missions: list[tuple[str, Path]],
              chunk_frames: int = 0) -> Path:
    lines = [f'recipe = "{recipe}"', f'out_dir = "{out}"', f"chunk_frames = {chunk_frames}",
             "[map]", f'directory = "{map_dir}"']
    for name, rec in missions:
        lines += ["[[missions]]", f'name = "{name}"', f'recording = "{rec}"']
    path.write_text("\n".join(lines) + "\n")
    return path


def _poses(output: Path) -> list[tuple[int, str, Any]]:
    return [
        (r.stamp_ns, r.status.value, None if r.world_from_cam is None else r.world_from_cam.matrix)
        for r in read_results(output)
    ]


def _same(a: Path, b: Path) -> bool:
    pa, pb = _poses(a), _poses(b)
    return len(pa) == len(pb) and all(
        x[:2] == y[:2] and ((x[2] is None and y[2] is None) or (x[2] is not None and y[2] is not None and np.allclose(x[2], y[2], rtol=0, atol=1e-9)))
        for x, y in zip(pa, pb, strict=True)
    )


def _run(label: str, campaign: Path, executor: str, reference: Path | None, **kwargs: Any) -> dict[str, Any]:
    load = os.getloadavg()[0]
    start = time.perf_counter()
    result = run_campaign(load_campaign(campaign), executor, overwrite=True, quiet=True, **kwargs)
    wall = time.perf_counter() - start
    failed = [o.name for o in result.outcomes if o.status != "done"]
    same = None
    if reference is not None:
        same = all(_same(result.out_dir / o.name / "localized.mcap", reference / o.name / "localized.mcap") for o in result.outcomes)
    row = {
        "run": label,
        "executor": executor,
        "missions": len(result.outcomes),
        "frames": sum(o.frames for o in result.outcomes),
        "wall_s": round(wall, 2),
        "worker_s": round(sum(o.seconds for o in result.outcomes), 2),
        "worker_cpu_s": round(sum(o.cpu_seconds for o in result.outcomes), 2),
        "mission_worker_s": {o.name: round(o.seconds, 2) for o in result.outcomes},
        "chunks": {o.name: o.chunks for o in result.outcomes},
        "failed": failed,
        "same_poses_as_local": same,
        "load_avg_1min_at_start": round(load, 2),
    }
    print(f"{label:>24}: {row['wall_s']:6.1f} s wall, {row['worker_s']:6.1f} worker s, {row['worker_cpu_s']:6.1f} worker CPU s, "
          f"{row['frames']} frames, same poses as local: {same}, load {row['load_avg_1min_at_start']}", flush=True)
    return row


def _ray_init(cpus: int) -> float:
    import ray

    start = time.perf_counter()
    ray.init(num_cpus=cpus, include_dashboard=False, logging_level="WARNING")
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--missions", type=int, default=4)
    parser.add_argument("--frames", type=int, default=12, help="frames per mission")
    parser.add_argument("--cpus", type=int, default=2, help="CPUs of the parallel Ray instance")
    parser.add_argument("--long-frames", type=int, default=24, help="frames of the long mission (0: skip)")
    parser.add_argument("--chunk-frames", type=int, default=8)
    parser.add_argument("--repeat", type=int, default=1, help="repeat each run; the fastest counts")
    parser.add_argument("--work-dir", type=Path, help="where simulations and outputs go (default: a temp dir)")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "batch_ray.json")
    args = parser.parse_args(argv)
    import ray

    with tempfile.TemporaryDirectory(prefix="batch_ray_") as tmp:
        work = args.work_dir or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        recipe = work / "bench.toml"
        recipe.write_text(RECIPE)
        strengths = np.linspace(0.3, 0.7, args.missions)
        sims = [
            simulate(SynthConfig(env="underwater", frames=args.frames, width=320, height=240, seed=3,
                                 strength=float(s), map_strength=0.5), work / f"sim{i}")
            for i, s in enumerate(strengths)
        ]
        map_dir = work / "map"
        with torch_threads(1):
            build_map(sims[0].map_path, map_dir, load_recipe(recipe), quiet=True)
        missions = [(f"m{i}", s.mission_path) for i, s in enumerate(sims)]
        n = len(missions)
        # Warm-up (untimed): the driver's first mission pays imports and weight loading.
        _run("warm-up (untimed)", _campaign(work / "warm.toml", recipe, map_dir, work / "out-warm", missions[:1]),
             "local", None)
        local = _campaign(work / "local.toml", recipe, map_dir, work / "out-local", missions)
        ray1 = _campaign(work / "ray1.toml", recipe, map_dir, work / "out-ray1", missions)
        rayn = _campaign(work / "rayn.toml", recipe, map_dir, work / "out-rayn", missions)
        runs: dict[str, list[dict[str, Any]]] = {"local": [], "ray-1cpu": [], f"ray-{args.cpus}cpu": []}
        inits: dict[str, list[float]] = {"1cpu": [], f"{args.cpus}cpu": []}
        for r in range(args.repeat):
            tag = f" #{r + 1}" if args.repeat > 1 else ""
            runs["local"].append(_run("local" + tag, local, "local", None))
            inits["1cpu"].append(_ray_init(1))
            runs["ray-1cpu"].append(_run("ray-1cpu" + tag, ray1, "ray", work / "out-local"))
            ray.shutdown()
            inits[f"{args.cpus}cpu"].append(_ray_init(args.cpus))
            runs[f"ray-{args.cpus}cpu"].append(_run(f"ray-{args.cpus}cpu" + tag, rayn, "ray", work / "out-local"))
            ray.shutdown()
        # the fastest of the repeats: the least disturbed by the other jobs on this machine
        rows = [min(rs, key=lambda row: row["wall_s"]) for rs in runs.values()]
        long_rows: list[dict[str, Any]] = []
        if args.long_frames:
            long_sim = simulate(SynthConfig(env="underwater", frames=args.long_frames, width=320, height=240, seed=3,
                                            strength=0.5, map_strength=0.5), work / "sim-long")
            long_map = work / "map-long"
            with torch_threads(1):
                build_map(long_sim.map_path, long_map, load_recipe(recipe), quiet=True)
            one = [("long", long_sim.mission_path)]
            long_rows.append(_run("long whole (local)", _campaign(work / "long.toml", recipe, long_map, work / "out-long", one),
                                  "local", None))
            _ray_init(args.cpus)
            long_rows.append(_run(f"long chunked (ray-{args.cpus}cpu)", _campaign(
                work / "long-chunked.toml", recipe, long_map, work / "out-long-chunked", one, args.chunk_frames),
                "ray", work / "out-long"))
            ray.shutdown()
    local_row, ray1_row, rayn_row = rows
    # Ray's overhead per mission, three ways: (a) the 1-CPU Ray run against the local run (both
    # serial; sensitive to the load of this shared machine), (b) the 1-CPU Ray run's wall time
    # outside its tasks' own seconds: scheduling, shipping jobs and results, starting a worker
    # and its first import of torch (the local run has no such time).
    overhead_vs_local = (ray1_row["wall_s"] - local_row["wall_s"]) / n
    overhead_outside = (ray1_row["wall_s"] - ray1_row["worker_s"]) / n
    # (c) CPU seconds of the same work inside Ray's tasks against local (building the
    # localizer from the shipped parts, reading the map from the object store)
    cpu_in_tasks = (ray1_row["worker_cpu_s"] - local_row["worker_cpu_s"]) / n
    doc: dict[str, Any] = {
        "benchmark": "batch_ray",
        "command": "python benchmarks/batch_ray.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "shared_with_other_jobs": True},
        "versions": {**versions(), "ray": ray.__version__},
        "config": {"missions": n, "frames_per_mission": args.frames, "cpus": args.cpus, "repeat": args.repeat,
                   "long_frames": args.long_frames, "chunk_frames": args.chunk_frames, "recipe": RECIPE},
        "ray_init_s": {k: round(min(v), 2) for k, v in inits.items()},
        "runs": rows,
        "all_runs": runs,
        "long_mission": long_rows,
        "ray_overhead_per_mission_s": {
            "ray_1cpu_minus_local": round(overhead_vs_local, 2),
            "outside_tasks": round(overhead_outside, 2),
            "cpu_in_tasks_vs_local": round(cpu_in_tasks, 2),
        },
        "ray_speedup": round(local_row["wall_s"] / rayn_row["wall_s"], 2),
    }
    if long_rows:
        doc["long_mission_speedup"] = round(long_rows[0]["wall_s"] / long_rows[1]["wall_s"], 2)
    print(f"Ray start-up: {doc['ray_init_s']} s, not in the walls above")
    print(f"Ray overhead per mission: {overhead_vs_local:.2f} s ((ray-1cpu - local) / {n}), "
          f"{overhead_outside:.2f} s (ray-1cpu wall outside its tasks / {n}), "
          f"{cpu_in_tasks:+.2f} CPU s in its tasks vs local; "
          f"speed-up with {args.cpus} CPUs: {doc['ray_speedup']:.2f}x")
    if long_rows:
        print(f"long mission ({args.long_frames} frames, chunks of {args.chunk_frames}): {doc['long_mission_speedup']:.2f}x")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"saved {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
