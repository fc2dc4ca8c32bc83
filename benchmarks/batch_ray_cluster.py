"""`logproc batch` on a two-node Ray cluster on this machine, against the local executor.

Starts a Ray head (`ray start --head --num-cpus 1`), runs the campaign on it through the CLI
(`logproc batch CAMPAIGN --executor ray --address HEAD`), joins a second raylet
(`ray start --address HEAD --num-cpus 1`) and runs it again; the local executor runs the same
campaign first. Every run's poses are compared with the local run's, and the summary's
`nodes` says where the missions ran. The walls are the CLI's as a user sees them (imports,
connecting, reading the map included). The cluster is stopped at the end (`ray stop`: do not
run this beside another Ray cluster of the same user).

    python benchmarks/batch_ray_cluster.py [--missions 4] [--frames 12] [--port 6390]

Prints one line per run; saves benchmarks/results/batch_ray_cluster.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from batch_ray import RECIPE, _campaign, _same

from logproc.batch.mission import torch_threads
from logproc.mapping.build import build_map
from logproc.provenance import versions
from logproc.recipes import load_recipe
from logproc.synth.mission import SynthConfig, simulate


def _ray_cli() -> str:
    found = shutil.which("ray", path=str(Path(sys.executable).parent)) or shutil.which("ray")
    if found is None:
        raise SystemExit("the `ray` command is not installed (pip install 'logproc[ray]')")
    return found


def _batch(label: str, campaign: Path, extra: list[str], reference: Path | None) -> dict[str, Any]:
    load = os.getloadavg()[0]
    cmd = [sys.executable, "-m", "logproc", "batch", str(campaign), "--overwrite", "-q", *extra]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    summary = json.loads((campaign.parent / campaign.stem / "summary.json").read_text())
    outcomes = summary["missions"]
    same = None
    if reference is not None:
        same = all(
            _same(campaign.parent / campaign.stem / o["name"] / "localized.mcap", reference / o["name"] / "localized.mcap")
            for o in outcomes
        )
    nodes_per_mission = {o["name"]: o["nodes"] for o in outcomes}
    row = {
        "run": label,
        "command": " ".join(["logproc", *cmd[3:]]),
        "rc": proc.returncode,
        "missions": len(outcomes),
        "done": summary["totals"]["done"],
        "frames": summary["totals"]["frames"],
        "wall_s": round(wall, 2),
        "worker_s": round(summary["totals"]["seconds"], 2),
        "nodes": summary["totals"]["nodes"],
        "nodes_per_mission": nodes_per_mission,
        "same_poses_as_local": same,
        "load_avg_1min_at_start": round(load, 2),
    }
    if proc.returncode != 0:
        row["stderr_tail"] = proc.stderr[-2000:]
    print(
        f"{label:>18}: rc {proc.returncode}, {row['wall_s']:6.1f} s wall, {row['worker_s']:6.1f} worker s, "
        f"{row['done']}/{row['missions']} missions, {len(row['nodes'])} node(s), same poses as local: {same}, "
        f"load {row['load_avg_1min_at_start']}",
        flush=True,
    )
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--missions", type=int, default=4)
    parser.add_argument("--frames", type=int, default=12, help="frames per mission")
    parser.add_argument("--port", type=int, default=6390, help="the head's GCS port")
    parser.add_argument("--work-dir", type=Path, help="where simulations and outputs go (default: a temp dir)")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "batch_ray_cluster.json")
    args = parser.parse_args(argv)
    ray = _ray_cli()
    head = f"127.0.0.1:{args.port}"
    env_note = {"RAY_USAGE_STATS_ENABLED": "0"}
    os.environ.update(env_note)
    with tempfile.TemporaryDirectory(prefix="batch_ray_cluster_") as tmp:
        work = args.work_dir or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        recipe = work / "bench.toml"
        recipe.write_text(RECIPE)
        sims = [
            simulate(SynthConfig(env="underwater", frames=args.frames, width=320, height=240, seed=3,
                                 strength=float(s), map_strength=0.5), work / f"sim{i}")
            for i, s in enumerate(np.linspace(0.3, 0.7, args.missions))
        ]
        map_dir = work / "map"
        with torch_threads(1):
            build_map(sims[0].map_path, map_dir, load_recipe(recipe), quiet=True)
        missions = [(f"m{i}", s.mission_path) for i, s in enumerate(sims)]
        camps = {name: _campaign(work / f"{name}.toml", recipe, map_dir, work / name, missions)
                 for name in ("local", "one-node", "two-node")}
        rows = [_batch("local", camps["local"], ["--executor", "local"], None)]
        started = time.perf_counter()
        try:
            subprocess.run([ray, "start", "--head", "--num-cpus", "1", "--port", str(args.port),
                            "--include-dashboard=false", "--disable-usage-stats"],
                           check=True, capture_output=True, text=True)
            head_s = time.perf_counter() - started
            rows.append(_batch("ray 1 node", camps["one-node"], ["--executor", "ray", "--address", head], work / "local"))
            started = time.perf_counter()
            subprocess.run([ray, "start", "--address", head, "--num-cpus", "1", "--disable-usage-stats"],
                           check=True, capture_output=True, text=True)
            join_s = time.perf_counter() - started
            rows.append(_batch("ray 2 nodes", camps["two-node"], ["--executor", "ray", "--address", head], work / "local"))
        finally:
            subprocess.run([ray, "stop", "--force"], check=False, capture_output=True)
    local, one, two = rows
    doc: dict[str, Any] = {
        "benchmark": "batch_ray_cluster",
        "command": "python benchmarks/batch_ray_cluster.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "versions": versions(),
        "config": {"missions": args.missions, "frames_per_mission": args.frames, "recipe": RECIPE,
                   "cluster": "two raylets on this machine, 1 CPU each (ray start --head / ray start --address)"},
        "ray_start_s": {"head": round(head_s, 2), "second_node": round(join_s, 2)},
        "runs": rows,
        "speedup_two_nodes_vs_one": round(one["wall_s"] / two["wall_s"], 2),
        "speedup_two_nodes_vs_local": round(local["wall_s"] / two["wall_s"], 2),
    }
    print(f"ray start: head {head_s:.1f} s, second node {join_s:.1f} s (not in the walls above)")
    print(f"two nodes vs one: {doc['speedup_two_nodes_vs_one']:.2f}x; two nodes vs local: "
          f"{doc['speedup_two_nodes_vs_local']:.2f}x")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"saved {args.out}")
    ok = all(r["rc"] == 0 for r in rows) and one["same_poses_as_local"] and two["same_poses_as_local"]
    return 0 if ok and len(two["nodes"]) == 2 else 1


if __name__ == "__main__":
    sys.exit(main())
