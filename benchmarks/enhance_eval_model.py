"""Inliers raw vs CLAHE vs gray-world vs a given enhancer file on one recording.

    python benchmarks/enhance_eval_model.py REC --model ENHANCER.pt [--gt GT.tum] [--name NAME]

Same measures as ``enhance_inliers.py`` (see ``enhance_common``), for a model trained
elsewhere (e.g. the 10-epoch model of ``enhance_train_speed.py`` on its own mission).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from enhance_common import evaluate, load_posed_frames, make_front_end, write_result


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("recording", type=Path)
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--gt", type=Path, help="TUM ground truth of the recording's frames")
    ap.add_argument("--max-frames", type=int, default=60)
    ap.add_argument("--pairs", type=int, default=24)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--name", default="model", help="result file enhance_eval_NAME.json")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from logproc.frontend.enhance.apply import ClaheEnhancer, GrayWorldEnhancer, LearnedEnhancer
    from logproc.models.enhancer import load_checkpoint

    frames, poses, camera = load_posed_frames(args.recording, args.gt, args.max_frames)
    front = make_front_end(1024)
    methods = {
        "raw": lambda image: image,
        "clahe": ClaheEnhancer().enhance,
        "grayworld": GrayWorldEnhancer().enhance,
        "learned": LearnedEnhancer(args.model, "auto").enhance,
    }
    scores = {}
    for name, fn in methods.items():
        s = evaluate(frames, fn, front, poses=poses, camera=camera, max_pairs=args.pairs)
        scores[name] = {k: round(v, 1) for k, v in s.items()}
        print(name, scores[name], flush=True)
    ck = load_checkpoint(args.model)
    payload = {
        "what": "matcher inliers per method (XFeat 1024 + LighterGlue), mean per pair",
        "command": " ".join(["python", *sys.argv]),
        "recording": str(args.recording),
        "model": {
            "path": str(args.model),
            "epoch": ck.epoch,
            "step": ck.step,
            "config": ck.train_config,
        },
        "trained_on": [r.path for r in ck.data.recordings],
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "scores": scores,
    }
    print(f"-> {write_result(f'enhance_eval_{args.name}.json', payload)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
