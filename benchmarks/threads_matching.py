"""Why frames are matched side by side: the same LighterGlue pairs with 1 or 2 numeric threads
in one Python thread, and split over 2 Python threads with 1 numeric thread each.

    python benchmarks/threads_matching.py [--pairs 30] [--keypoints 1024]

Prints the three wall times and writes ``benchmarks/results/threads_matching.json``. Run it on
a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=30, help="pairs matched in each setting (even)")
    ap.add_argument("--keypoints", type=int, default=1024)
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "threads_matching.json")
    args = ap.parse_args()
    import cv2
    import torch

    from logproc.frontend.config import FeaturesConfig, MatchingConfig
    from logproc.frontend.features import make_extractor
    from logproc.frontend.matching import make_matcher

    extractor = make_extractor(FeaturesConfig(extractor="xfeat", max_keypoints=args.keypoints))
    matcher = make_matcher(MatchingConfig(), "xfeat")
    rng = np.random.default_rng(0)
    image = cv2.GaussianBlur((rng.random((480, 640, 3)) * 255).astype(np.uint8), (0, 0), 2)
    a, b = extractor.extract(image), extractor.extract(np.ascontiguousarray(np.roll(image, 5, axis=1)))

    def work(count: int) -> None:
        for _ in range(count):
            matcher.match(a, b)

    work(2)  # warm-up
    result: dict[str, object] = {"pairs": args.pairs, "keypoints": [len(a), len(b)]}
    for threads in (1, 2):
        torch.set_num_threads(threads)
        start = time.perf_counter()
        work(args.pairs)
        result[f"one_python_thread_{threads}_numeric_s"] = time.perf_counter() - start
    torch.set_num_threads(1)
    workers = [threading.Thread(target=work, args=(args.pairs // 2,)) for _ in range(2)]
    start = time.perf_counter()
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    result["two_python_threads_1_numeric_s"] = time.perf_counter() - start
    for key, value in result.items():
        print(f"{key}: {value:.2f}" if isinstance(value, float) else f"{key}: {value}")
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
