"""Levelling by gravity replayed on bench outputs run without it.

Levelling is the last step of a localize run (after every check; no stage builds on a levelled
pose), so a run with it equals a run without it followed by that step. This script takes each
case's output of CONFIG (a configuration like ``default`` with ``[imu] level_sigma_deg = 0``),
rebuilds the frames' states from it (status, stage, pose, covariance), and runs the same step
with the functions the pipeline calls (``levelling_gravity``, ``level_poses``, with the
``default`` recipe's settings; the map's ground plane from the map the run used), then scores
both against the ground truth.

    python benchmarks/levelling_offline.py WORK_DIR CONFIG BENCH_DIR [--sigma-deg 1] [--cases A,B] [--out FILE.json]

``--check OTHER``: also compare the replayed poses with those of OTHER's outputs in WORK_DIR (a
run with levelling), frame by frame.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from logproc.geometry import rotation_error_deg, translation_error
from logproc.io import open_recording, read_results
from logproc.io.pose_files import read_tum
from logproc.localization.imu import mission_imu
from logproc.localization.imu_checks import judged_ups
from logproc.localization.levelling import level_poses, levelling_gravity
from logproc.localization.plane.phase import ground_of
from logproc.localization.run import LEVELLED_STAGES
from logproc.localization.state import FrameState
from logproc.mapping.store import open_map
from logproc.recipes import load_recipe
from logproc.records import LocalizationResult


def replay(run: Path, config: str, bench_dir: Path, sigma_deg: float) -> tuple[list[LocalizationResult], list[FrameState]]:
    """The results of ``run`` and the states after the levelling step."""
    out = run / f"{config}.mcap"
    results = read_results(out)
    recipe = load_recipe("default")  # the checks' and the plane stage's settings levelling runs with
    checks = dataclasses.replace(recipe.imu, level_sigma_deg=sigma_deg)
    with open_recording(out) as rec:
        map_dir = Path(rec.metadata()["logproc.inputs"]["map"])
    states = [
        FrameState(status=r.status, stage=r.stage, cam_from_world=None if r.world_from_cam is None else r.world_from_cam.inverse(),
                   num_inliers=r.num_inliers,
                   covariance=None if r.covariance is None else np.asarray(r.covariance, dtype=np.float64).reshape(6, 6))
        for r in results
    ]
    ground, _ = ground_of(open_map(map_dir), recipe.plane, seed=recipe.seed)
    if ground is None:
        return results, states
    with open_recording(bench_dir / run.name / "mission.mcap") as rec:
        imu = mission_imu([r.stamp_ns for r in results], rec, checks.up_window_s)
    ups = judged_ups(imu, checks.min_up_span_s)
    gravity = levelling_gravity(checks, ground.normal_xyz, [r.stamp_ns for r in results], states, imu, ups)
    if gravity is not None:
        level_poses(states, gravity, stages=LEVELLED_STAGES)
    return results, states


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("work_dir", type=Path)
    parser.add_argument("config")
    parser.add_argument("bench_dir", type=Path, help="the cases' folders (mission.mcap, mission_gt.tum)")
    parser.add_argument("--sigma-deg", type=float, default=1.0)
    parser.add_argument("--cases", default="", help="comma-separated (default: every case run)")
    parser.add_argument("--check", default="", help="a configuration run with levelling, to compare with")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    wanted = set(filter(None, args.cases.split(",")))
    rows = []
    for run in sorted(p.parent for p in (args.work_dir / args.config).glob("*/result.json")):
        if wanted and run.name not in wanted:
            continue
        (tight_m, tight_deg), (loose_m, loose_deg) = json.loads((run / "spec.json").read_text())["case"]["thresholds"]
        truth = {p.stamp_ns: p.parent_from_child for p in read_tum(args.bench_dir / run.name / "mission_gt.tum")}
        results, states = replay(run, args.config, args.bench_dir, args.sigma_deg)
        counts: dict[str, float] = {"frames": len(truth)}
        for label, poses in (("before", [r.world_from_cam for r in results]),
                             ("after", [None if s.cam_from_world is None else s.cam_from_world.inverse() for s in states])):
            tight = loose = localized = 0
            for r, pose in zip(results, poses, strict=True):
                gt = truth.get(r.stamp_ns)
                if pose is None or gt is None:
                    continue
                t, rot = translation_error(pose, gt), rotation_error_deg(pose, gt)
                localized += 1
                tight += t <= tight_m and rot <= tight_deg
                loose += t <= loose_m and rot <= loose_deg
            counts.update({f"{label}_tight": tight, f"{label}_loose": loose, f"{label}_wrong": localized - loose})
        if args.check:
            other = read_results(args.work_dir / args.check / run.name / f"{args.check}.mcap")
            gaps = [translation_error(o.world_from_cam, s.cam_from_world.inverse()) for o, s in zip(other, states, strict=True)
                    if o.world_from_cam is not None and s.cam_from_world is not None]
            counts["check_same_status"] = all((o.world_from_cam is None) == (s.cam_from_world is None) for o, s in zip(other, states, strict=True))
            counts["check_max_m"] = max(gaps, default=0.0)
        rows.append((run.name, counts))
        print(run.name, counts)
    by_split: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for case, counts in rows:
        split = case.rsplit("-", 1)[1].rstrip("0123456789")
        for k in ("frames", "before_tight", "before_loose", "before_wrong", "after_tight", "after_loose", "after_wrong"):
            by_split[split][k] += int(counts[k])
    for split, c in by_split.items():
        n = c["frames"]
        print(f"{split}: tight {100 * c['before_tight'] / n:.1f} -> {100 * c['after_tight'] / n:.1f} %, loose "
              f"{100 * c['before_loose'] / n:.1f} -> {100 * c['after_loose'] / n:.1f} %, wrong "
              f"{100 * c['before_wrong'] / n:.1f} -> {100 * c['after_wrong'] / n:.1f} % ({n} frames)")
    if args.out is not None:
        args.out.write_text(json.dumps({"cases": dict(rows), "splits": by_split}, indent=1, default=float) + "\n")


if __name__ == "__main__":
    main()
