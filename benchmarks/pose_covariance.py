"""How well the per-pose covariance describes the true error: per bench case, the share of
localized frames whose error falls inside the 95 % ellipsoid of their covariance (position,
rotation and both), from the outputs of a ``logproc bench`` run.

    python benchmarks/pose_covariance.py WORK_DIR --config default [--bench-dir DIR]

A calibrated covariance puts 95 % of the errors inside; fewer means it is over-confident.
Writes ``benchmarks/results/pose_covariance_<config>.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from logproc.eval.manifest import default_bench_dir, load_manifest
from logproc.io import read_results
from logproc.io.pose_files import read_tum
from logproc.localization.pose_estimation import pose_difference

CHI2_95 = {3: 7.815, 6: 12.592}


def coverage(output: Path, gt_file: Path) -> dict[str, float]:
    gt = {s.stamp_ns: s.parent_from_child for s in read_tum(gt_file)}
    inside = {"position": 0, "rotation": 0, "pose": 0}
    n = 0
    for r in read_results(output):
        truth = gt.get(r.stamp_ns)
        if r.world_from_cam is None or r.covariance is None or truth is None:
            continue
        cov = np.asarray(r.covariance).reshape(6, 6)
        err = pose_difference(r.world_from_cam, truth)
        n += 1
        inside["position"] += float(err[:3] @ np.linalg.solve(cov[:3, :3], err[:3])) <= CHI2_95[3]
        inside["rotation"] += float(err[3:] @ np.linalg.solve(cov[3:, 3:], err[3:])) <= CHI2_95[3]
        inside["pose"] += float(err @ np.linalg.solve(cov, err)) <= CHI2_95[6]
    return {"frames": n, **{k: v / n if n else float("nan") for k, v in inside.items()}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("work_dir", type=Path)
    ap.add_argument("--config", default="default")
    ap.add_argument("--bench-dir", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    manifest = load_manifest(args.bench_dir or default_bench_dir())
    rows = {}
    for case in manifest.cases:
        output = args.work_dir / args.config / case.name / f"{args.config}.mcap"
        if output.is_file():
            rows[case.name] = coverage(output, case.query_gt)
    frames = sum(r["frames"] for r in rows.values())
    pooled = {k: sum(r[k] * r["frames"] for r in rows.values() if r["frames"]) / max(1, frames)
              for k in ("position", "rotation", "pose")}
    print("| case | frames with covariance | position inside 95 % | rotation | pose (6-D) |")
    print("|---|---|---|---|---|")
    for name, r in {**rows, "all": {"frames": frames, **pooled}}.items():
        print(f"| {name} | {r['frames']} | {100 * r['position']:.1f} % | {100 * r['rotation']:.1f} % | {100 * r['pose']:.1f} % |")
    out = args.out or Path(__file__).resolve().parent / "results" / f"pose_covariance_{args.config}.json"
    out.write_text(json.dumps({"command": " ".join(sys.argv), "cases": rows, "pooled": pooled}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
