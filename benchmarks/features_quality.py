"""Matching quality on homography-warped real frames of every bench case (clean and murky).

Each chosen query frame is warped by a seeded random homography (rotation up to 20 deg,
scale 0.8-1.25, tilt, shift); the frame and its warp are extracted and matched with the
extractor's own matcher (``auto``). A match is correct when the true homography maps its first
keypoint within 3 px of its second. Per case and extractor: matches, correct matches,
precision at 3 px, RANSAC (homography, 3 px) inliers, and the share of pairs whose RANSAC
homography moves the image corners by less than 3 px from the true one.

    python benchmarks/features_quality.py [--bench-dir DIR] [--frames-per-case N] [--max-keypoints N]
"""

from __future__ import annotations

import argparse
from typing import Any

import cv2
import numpy as np
import torch
from features_common import (
    CASES_WITH_SPLIT,
    RESULTS,
    add_common_args,
    bench_dir,
    environment,
    manifest,
    random_homography,
    read_frames,
    table,
    write_results,
)
from numpy.typing import NDArray

from logproc.frontend.config import FeaturesConfig, MatchingConfig
from logproc.frontend.features import make_extractor
from logproc.frontend.matching import make_matcher, matched_keypoints

EXTRACTORS = ("xfeat", "aliked", "aliked-n16rot", "disk", "sift")


def pair_metrics(
    pa: NDArray[np.float32], pb: NDArray[np.float32], H: NDArray[np.float64], size: tuple[int, int]
) -> dict[str, Any]:
    """Correct matches under the true ``H`` and what a 3-px RANSAC homography recovers."""
    m = len(pa)
    out: dict[str, Any] = {
        "matches": m,
        "correct": 0,
        "precision": 0.0,
        "inliers": 0,
        "corner_error_px": None,
    }
    if m == 0:
        return out
    proj = cv2.perspectiveTransform(pa[None].astype(np.float64), H)[0]
    correct = np.linalg.norm(proj - pb, axis=1) < 3.0
    out["correct"] = int(correct.sum())
    out["precision"] = round(float(correct.mean()), 4)
    if m >= 4:
        H_est, mask = cv2.findHomography(pa, pb, cv2.RANSAC, 3.0, maxIters=2000, confidence=0.999)
        if H_est is not None and mask is not None:
            out["inliers"] = int(mask.sum())
            w, h = size
            corners = np.array([[[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]]], np.float64)
            err = np.linalg.norm(
                cv2.perspectiveTransform(corners, H_est) - cv2.perspectiveTransform(corners, H),
                axis=2,
            )
            out["corner_error_px"] = round(float(err.mean()), 3)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    parser.add_argument("--frames-per-case", type=int, default=5)
    parser.add_argument("--max-keypoints", type=int, default=512)
    parser.add_argument("--cases", nargs="+", default=list(CASES_WITH_SPLIT))
    parser.add_argument("--extractors", nargs="+", default=list(EXTRACTORS), choices=EXTRACTORS)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    bench = bench_dir(args.bench_dir)
    cases = manifest(bench)["cases"]
    env = environment(args.threads)

    # the same frames and homographies for every extractor
    pairs: dict[
        str, list[tuple[int, NDArray[np.uint8], NDArray[np.uint8], NDArray[np.float64]]]
    ] = {}
    for case in args.cases:
        n_query = int(cases[case]["n_query"])
        picks = np.unique(np.linspace(0, n_query - 1, args.frames_per_case).round().astype(int))
        frames = read_frames(bench / case / cases[case]["files"]["query"], indices=picks.tolist())
        pairs[case] = []
        for frame in frames:
            image = frame.rgb()
            h, w = image.shape[:2]
            rng = np.random.default_rng([args.seed, frame.index])
            H = random_homography(rng, w, h)
            warped = np.asarray(cv2.warpPerspective(image, H, (w, h)), dtype=np.uint8)
            pairs[case].append((frame.index, image, warped, H))

    results: list[dict[str, Any]] = []
    rows = []
    for name in args.extractors:
        extractor = make_extractor(FeaturesConfig(extractor=name, max_keypoints=args.max_keypoints))
        matcher = make_matcher(MatchingConfig(), name)
        for case in args.cases:
            per_pair = []
            for index, image, warped, H in pairs[case]:
                a, b = extractor.extract_batch([image, warped])
                pa, pb = matched_keypoints(a, b, matcher.match(a, b))
                metrics = pair_metrics(pa, pb, H, a.image_size)
                per_pair.append({"frame": index, "keypoints": [len(a), len(b)], **metrics})
            corner = [p["corner_error_px"] for p in per_pair]
            summary = {
                "extractor": name,
                "matcher": matcher.name,
                "case": case,
                "murky": case.endswith("_murky") or case == "pool_survey",
                "pairs": len(per_pair),
                "mean_keypoints": round(
                    float(np.mean([np.mean(p["keypoints"]) for p in per_pair])), 1
                ),
                "mean_matches": round(float(np.mean([p["matches"] for p in per_pair])), 1),
                "mean_correct": round(float(np.mean([p["correct"] for p in per_pair])), 1),
                "mean_precision": round(float(np.mean([p["precision"] for p in per_pair])), 4),
                "mean_inliers": round(float(np.mean([p["inliers"] for p in per_pair])), 1),
                "homography_success": round(
                    float(np.mean([c is not None and c < 3.0 for c in corner])), 3
                ),
                "per_pair": per_pair,
            }
            results.append(summary)
            row = [
                case,
                name,
                matcher.name,
                summary["mean_keypoints"],
                summary["mean_matches"],
                summary["mean_correct"],
                f"{summary['mean_precision']:.3f}",
                summary["mean_inliers"],
                f"{summary['homography_success']:.2f}",
            ]
            rows.append(row)
            print(table([row], HEADER).splitlines()[-1], flush=True)
    rows.sort(key=lambda r: (str(r[0]), str(r[1])))
    print()
    print(table(rows, HEADER))
    write_results(
        args.out or RESULTS / "features_quality.json",
        {
            "max_keypoints": args.max_keypoints,
            "frames_per_case": args.frames_per_case,
            "seed": args.seed,
            "threshold_px": 3.0,
            "environment": env,
            "results": results,
        },
    )


HEADER = [
    "case",
    "extractor",
    "matcher",
    "kpts",
    "matches",
    "correct",
    "prec@3px",
    "inliers",
    "H ok",
]

if __name__ == "__main__":
    main()
