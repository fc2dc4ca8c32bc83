"""Matcher inliers of the raw images against classical filters: CLAHE and Gaussian blurs.

Why this exists: the murky frames are noisy (0.9-13 grey levels of white noise at their own
scale, see ``logproc.frontend.enhance.apply.estimate_noise_std``), and a plain Gaussian blur raises
XFeat + LighterGlue inliers on real pairs and on homography pairs of every case, where CLAHE,
which raises the noise with the contrast, lowers homography-pair inliers in every case and
real-pair inliers in three of five. It is the evidence behind the enhancer's
``resample_noise`` and ``select_initial_filter`` training options. Same cases and counting as
``enhance_inliers.py``; no training.

    python benchmarks/enhance_classical.py [--cases temple_murky,subvo_murky,pool_survey,sim1,sim2]
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from enhance_common import bench_dir, evaluate, load_posed_frames, make_front_end, write_result
from enhance_inliers import case_arguments, case_paths

KEYS = ("real_inliers", "real_correct", "homography_inliers", "homography_correct")


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    case_arguments(ap, threads=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from logproc.frontend.enhance.apply import ClaheEnhancer, GaussianBlurEnhancer
    from logproc.frontend.enhance.training_data import estimate_noise_std

    bench = bench_dir(args.bench_dir)
    args.work_dir.mkdir(parents=True, exist_ok=True)
    front = make_front_end(1024)
    methods: dict[str, Callable[[Any], Any]] = {
        "raw": lambda image: image,
        "clahe": ClaheEnhancer().enhance,
        **{f"blur{s:g}": GaussianBlurEnhancer(s).enhance for s in (0.5, 0.7, 1.0, 1.5)},
    }
    results: dict[str, Any] = {}
    for case in args.cases.split(","):
        _, evaluation, gt = case_paths(case, bench, args.work_dir)
        frames, poses, camera = load_posed_frames(evaluation, gt)
        noise = np.mean([estimate_noise_std(f) for f in frames], axis=0) * 255
        scores = {
            name: evaluate(frames, fn, front, poses=poses, camera=camera, max_pairs=args.pairs)
            for name, fn in methods.items()
        }
        results[case] = {
            "frames": len(frames),
            "noise_std_grey_levels": [round(float(x), 2) for x in noise],
            "scores": {m: {k: round(v, 1) for k, v in s.items()} for m, s in scores.items()},
        }
        print(f"\n{case} ({len(frames)} frames, noise std {noise.mean():.2f} grey levels)")
        print("| method | " + " | ".join(KEYS) + " |\n|---|" + "---|" * len(KEYS))
        for name, s in scores.items():
            cells = " | ".join(f"{s.get(k, float('nan')):.1f}" for k in KEYS)
            print(f"| {name} | {cells} |", flush=True)
    payload = {
        "what": "matcher inliers per classical filter (XFeat 1024 + LighterGlue), mean per pair",
        "command": " ".join(["python", *sys.argv]),
        "threads": args.threads,
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "cases": results,
    }
    print(f"-> {write_result('enhance_classical.json', payload)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
