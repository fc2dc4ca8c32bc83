"""Matcher inliers raw vs CLAHE vs gray-world vs learned enhancer, on murky real and simulated data.

For each case an enhancer is trained (default :class:`~logproc.frontend.enhance.apply.TrainConfig`,
self-supervised on the case's own recordings: no clean images) and every method is scored with
the pipeline's XFeat + LighterGlue (see ``enhance_common``): inliers on real neighbouring frame
pairs (fundamental RANSAC; ``real_correct`` = matches within 2 px Sampson distance of the GT
epipolar geometry) and on homography pairs (homography RANSAC; ``correct`` = within 3 px of the
true map). Cases: ``temple_murky``, ``subvo_murky``, the turbid mission of
``pool_survey`` (``--bench-dir`` / ``LOGPROC_BENCH_DIR``), and simulated underwater missions
(``logproc.synth``, strengths 1 and 2).

    python benchmarks/enhance_inliers.py [--cases temple_murky,subvo_murky,pool_survey,sim1,sim2]
        [--clamp] [--validation-pairs N] [--no-resample-noise]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path
from typing import Any

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from enhance_common import bench_dir, evaluate, load_posed_frames, make_front_end, write_result

#: case -> (training recordings, evaluation recording, its GT) relative to the bench folder
BENCH_CASES = {
    "temple_murky": (
        ["temple_murky/map.mcap", "temple_murky/query.mcap"],
        "temple_murky/query.mcap",
        "temple_murky/query_gt.tum",
    ),
    "subvo_murky": (
        ["subvo_murky/map.mcap", "subvo_murky/query.mcap"],
        "subvo_murky/query.mcap",
        "subvo_murky/query_gt.tum",
    ),
    "pool_survey": (
        ["pool_survey/query.mcap"],
        "pool_survey/query.mcap",
        "pool_survey/query_gt.tum",
    ),
}
SIM_CASES = {"sim1": 1.0, "sim2": 2.0}


def case_paths(case: str, bench: Path, work: Path) -> tuple[list[Path], Path, Path]:
    if case in BENCH_CASES:
        train, evaluation, gt = BENCH_CASES[case]
        return [bench / p for p in train], bench / evaluation, bench / gt
    from logproc.synth.mission import SynthConfig, simulate

    sim = simulate(
        SynthConfig(env="underwater", frames=60, strength=SIM_CASES[case], seed=11),
        work / f"sim-underwater-{case}",
        quiet=True,
    )
    return [sim.mission_path], sim.mission_path, sim.mission_gt_tum


def case_arguments(ap: argparse.ArgumentParser, threads: int) -> None:
    """The options of a benchmark over these cases: bench and work folders, cases, threads,
    pairs per kind."""
    ap.add_argument("--bench-dir")
    ap.add_argument("--cases", default=",".join([*BENCH_CASES, *SIM_CASES]))
    ap.add_argument("--work-dir", type=Path, default=Path("/tmp/logproc-enhance-bench"))
    ap.add_argument(
        "--threads", type=int, default=threads, help="torch threads (1: fastest on a busy CPU)"
    )
    ap.add_argument("--pairs", type=int, default=24, help="pairs per kind and case (at most)")


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    case_arguments(ap, threads=1)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--clamp", action="store_true", help="train on the clamped image")
    ap.add_argument(
        "--resample-noise",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="each training view gets its own noise (default: TrainConfig's)",
    )
    ap.add_argument(
        "--validation-pairs", type=int, default=None, help="default: TrainConfig's; 0: last epoch"
    )
    ap.add_argument("--max-keypoints", type=int, default=1024, help="inference keypoints")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from logproc.frontend.enhance.apply import ClaheEnhancer, GrayWorldEnhancer, LearnedEnhancer
    from logproc.frontend.enhance.train import TrainConfig, train_enhancer
    from logproc.models.enhancer import load_checkpoint

    bench = bench_dir(args.bench_dir)
    args.work_dir.mkdir(parents=True, exist_ok=True)
    front = make_front_end(args.max_keypoints)
    given = {
        "resample_noise": args.resample_noise,
        "validation_pairs": args.validation_pairs,
    }
    config = dataclasses.replace(
        TrainConfig(),
        epochs=args.epochs,
        device="auto",
        clamp=args.clamp,
        **{k: v for k, v in given.items() if v is not None},
    )
    results: dict[str, Any] = {}
    for case in args.cases.split(","):
        train, evaluation, gt = case_paths(case, bench, args.work_dir)
        model = args.work_dir / f"enhancer-{case}-{config.fingerprint()}.pt"
        t0 = time.perf_counter()
        train_enhancer(train, config, model, resume=True, quiet=True)
        train_s = time.perf_counter() - t0
        frames, poses, camera = load_posed_frames(evaluation, gt)
        methods = {
            "raw": lambda image: image,
            "clahe": ClaheEnhancer().enhance,
            "grayworld": GrayWorldEnhancer().enhance,
            "learned": LearnedEnhancer(model, "auto").enhance,
        }
        scores = {
            name: evaluate(frames, fn, front, poses=poses, camera=camera, max_pairs=args.pairs)
            for name, fn in methods.items()
        }
        learned = scores["learned"]
        best_other = {
            key: max(scores[m][key] for m in ("raw", "clahe"))
            for key in ("real_inliers", "real_correct", "homography_inliers", "homography_correct")
        }
        checkpoint = load_checkpoint(model)
        results[case] = {
            "best_epoch": checkpoint.best_epoch,
            "validation": checkpoint.validation,
            "train_recordings": [str(p) for p in train],
            "eval_recording": str(evaluation),
            "frames": len(frames),
            "train_s": round(train_s, 1),
            "scores": {m: {k: round(v, 1) for k, v in s.items()} for m, s in scores.items()},
            "learned_beats_raw_and_clahe": {
                key: learned[key] > best_other[key] for key in best_other
            },
        }
        print(
            f"\n{case} ({len(frames)} frames; trained in {train_s:.0f} s; "
            f"inference uses epoch {checkpoint.inference_epoch})"
        )
        print(
            "| method | real matches | real inliers | real GT-correct | H matches | H inliers | H correct |"
        )
        print("|---|---|---|---|---|---|---|")
        for name, s in scores.items():
            print(
                f"| {name} | {s['real_matches']:.1f} | {s['real_inliers']:.1f} | "
                f"{s.get('real_correct', float('nan')):.1f} | "
                f"{s['homography_matches']:.1f} | {s['homography_inliers']:.1f} | "
                f"{s['homography_correct']:.1f} |",
                flush=True,
            )
    payload = {
        "what": "matcher inliers per method (XFeat 1024 + LighterGlue), mean per pair",
        "command": " ".join(["python", *sys.argv]),
        "config": config.to_dict(),
        "threads": args.threads,
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "cases": results,
    }
    name = (
        "enhance_inliers.json"
        if args.cases == ap.get_default("cases")
        else (f"enhance_inliers_{args.cases.replace(',', '_')}.json")
    )
    print(f"-> {write_result(name, payload)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
