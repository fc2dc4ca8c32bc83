"""Can learned features match the simulator's mission frames to its survey frames?

For each environment and strength, every 4th mission frame is paired with the survey frame
that sees most of the same ground (by the exact geometry), both are matched with XFeat +
LighterGlue (the pipeline's default), and each match is checked against the ground truth:
the mission pixel's surface point (exact, from the render) projected into the survey frame
must land within 3 px of the matched keypoint. Prints, per case, the median number of
matches, of correct matches, the inlier ratio and the share of pairs with >= 50 correct
matches (the paper's anchor threshold); saves benchmarks/results/synth_matchability.json.

    python benchmarks/synth_matchability.py [--envs underwater,planetary,indoor] [--size 480x360]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from logproc.synth.mission import SynthConfig, render_frame
from logproc.synth.plan import build_site, plan_simulation
from logproc.synth.render import render


def best_map_frame(plan: Any, scene: Any, mission_pose: Any) -> int:
    """The survey frame that sees most of the ground this mission frame sees."""
    cam = plan.camera
    pts = render(scene, cam, mission_pose).points[::8, ::8].reshape(-1, 3)
    pts = pts[np.isfinite(pts[:, 0])]
    best, best_count = 0, -1
    for i, pose in enumerate(plan.map_poses()):
        uv, z = cam.project(pose.inverse(), pts)
        inside = (
            (z > 0)
            & (uv[:, 0] >= 0)
            & (uv[:, 1] >= 0)
            & (uv[:, 0] < cam.width)
            & (uv[:, 1] < cam.height)
        )
        if inside.sum() > best_count:
            best, best_count = i, int(inside.sum())
    return best


def main(argv: list[str] | None = None) -> int:
    from logproc.frontend.config import MatchingConfig
    from logproc.frontend.features import PRESETS, make_extractor
    from logproc.frontend.matching import make_matcher

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="underwater,planetary,indoor,clear")
    parser.add_argument("--strengths", default="0,1,2")
    parser.add_argument("--size", default="480x360")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--every", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--out", default=str(Path(__file__).parent / "results" / "synth_matchability.json")
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(2)
    width, height = (int(v) for v in args.size.split("x"))
    extractor = make_extractor(PRESETS["xfeat-512"])
    matcher = make_matcher(MatchingConfig(), "xfeat")
    results = []
    for env in args.envs.split(","):
        base = SynthConfig(env=env, frames=args.frames, width=width, height=height, seed=args.seed)
        plan = plan_simulation(base)
        scene = build_site(plan)
        mission_poses = plan.mission_poses()
        picks = list(range(0, args.frames, args.every))
        pairs = {j: best_map_frame(plan, scene, mission_poses[j]) for j in picks}
        for strength in (float(s) for s in args.strengths.split(",")):
            t0 = time.perf_counter()
            counts, correct = [], []
            for j, i in pairs.items():
                tj, ti = float(plan.mission_times_s[j]), float(plan.map_times_s[i])
                img_q = render_frame(scene, plan, plan.mission_traj, tj, j, 2, strength)
                img_m = render_frame(scene, plan, plan.map_traj, ti, i, 1, strength)
                fq, fm = extractor.extract(img_q), extractor.extract(img_m)
                m = matcher.match(fq, fm)
                counts.append(len(m))
                if len(m) == 0:
                    correct.append(0)
                    continue
                kq = fq.keypoints[m.indices[:, 0]]
                km = fm.keypoints[m.indices[:, 1]]
                points = render(scene, plan.camera, mission_poses[j]).points
                rows = np.clip(np.round(kq[:, 1]).astype(int), 0, height - 1)
                cols = np.clip(np.round(kq[:, 0]).astype(int), 0, width - 1)
                # Exact 3-D point of the keypoint's pixel (nearest pixel centre; < 0.5 px away).
                X = points[rows, cols]
                uv, z = plan.camera.project(plan.map_poses()[i].inverse(), X)
                err = np.linalg.norm(uv - km, axis=1)
                correct.append(int(np.sum((err < 3.0) & (z > 0))))
            c = np.array(correct)
            n = np.array(counts)
            r = {
                "env": env,
                "strength": strength,
                "pairs": len(pairs),
                "median_matches": float(np.median(n)),
                "median_correct": float(np.median(c)),
                "inlier_ratio": float(c.sum() / max(n.sum(), 1)),
                "pairs_with_50_correct": float(np.mean(c >= 50)),
                "seconds": round(time.perf_counter() - t0, 1),
            }
            results.append(r)
            print(
                f"{env:10s} strength {strength:3.1f}: {r['pairs']} mission/survey pairs, median matches "
                f"{r['median_matches']:5.0f}, correct {r['median_correct']:5.0f} (ratio {r['inlier_ratio']:.2f}), "
                f">=50 correct in {100 * r['pairs_with_50_correct']:3.0f} % of pairs"
            )
    record = {
        "benchmark": "synth_matchability",
        "command": "python benchmarks/synth_matchability.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "features": "xfeat-512 + lighterglue (logproc.stages defaults)",
        "size": args.size,
        "frames_per_pass": args.frames,
        "results": results,
    }
    Path(args.out).write_text(json.dumps(record, indent=2) + "\n")
    print(f"saved {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
