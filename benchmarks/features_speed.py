"""Extraction and matching time at 640x480, logproc against calling kornia / OpenCV directly.

For every extractor (512 and 1024 keypoints): median ms per image through logproc's
``Extractor.extract`` and through the library call it wraps (same model object, image
conversion included on both sides), measured interleaved in one run so machine load hits both
alike; the same for one pair through logproc's matcher and kornia's ``LightGlue`` forward /
``match_smnn``; figures are the fastest of the timed calls (the least disturbed on a
shared machine; medians are in the JSON too). Plus ``match_many`` (one query against 10 frames, per pair): the CPU default
(kornia's forward per pair, with point pruning) and the padded batch.

    python benchmarks/features_speed.py [--bench-dir DIR] [--repeats N]
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
import torch
from features_common import (
    RESULTS,
    add_common_args,
    bench_dir,
    environment,
    median_ms,
    read_frames,
    table,
    write_results,
)

from logproc.frontend.config import FeaturesConfig, MatchingConfig
from logproc.frontend.features import Features, make_extractor
from logproc.frontend.matching import GlueMatcher, MutualNearestNeighbour, make_matcher

EXTRACTORS = ("xfeat", "aliked", "aliked-n16rot", "disk", "sift")


def interleaved(fns: dict[str, Callable[[], Any]], repeats: int) -> dict[str, list[float]]:
    """Seconds per call of each function, alternating them (order rotated every round)."""
    names = list(fns)
    for name in names:  # warm-up: lazy initialisation, allocator
        fns[name]()
    times: dict[str, list[float]] = {name: [] for name in names}
    for r in range(repeats):
        order = names[r % len(names) :] + names[: r % len(names)]
        for name in order:
            start = time.perf_counter()
            fns[name]()
            times[name].append(time.perf_counter() - start)
    return times


def direct_extract(extractor: Any, image: np.ndarray) -> Callable[[], Any]:
    """The library call logproc wraps, on the same model, as a kornia user would write it."""
    n = extractor.config.max_keypoints
    name = extractor.name
    if name == "sift":
        import cv2

        gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        return lambda: extractor._sift.detectAndCompute(gray, None)
    model = extractor.model

    def rgb_tensor() -> torch.Tensor:
        return torch.from_numpy(image).permute(2, 0, 1)[None].float() / 255.0

    if name == "xfeat":

        def run() -> Any:
            with torch.inference_mode():
                return model.detectAndCompute(rgb_tensor(), top_k=n)

    elif name == "disk":

        def run() -> Any:
            with torch.inference_mode():
                return model(rgb_tensor(), n=n, pad_if_not_divisible=True)

    else:

        def run() -> Any:
            with torch.inference_mode():
                return model(rgb_tensor())

    return run


def direct_match(matcher: Any, a: Features, b: Features) -> Callable[[], Any]:
    if isinstance(matcher, MutualNearestNeighbour):
        from kornia.feature import match_smnn

        def run_nn() -> Any:
            with torch.inference_mode():
                return match_smnn(
                    torch.from_numpy(a.descriptors), torch.from_numpy(b.descriptors), 0.9
                )

        return run_nn
    assert isinstance(matcher, GlueMatcher)
    net = matcher.net

    def data(f: Features) -> dict[str, torch.Tensor]:
        return {
            "keypoints": torch.from_numpy(f.keypoints)[None],
            "descriptors": torch.from_numpy(f.descriptors)[None],
            "image_size": torch.tensor([f.image_size], dtype=torch.float32),
        }

    def run() -> Any:
        with torch.inference_mode():
            return net({"image0": data(a), "image1": data(b)})

    return run


def min_ms(samples: list[float]) -> float:
    return round(1000.0 * min(samples), 2)


def measure(
    name: str, n: int, images: list[np.ndarray], repeats: int
) -> tuple[dict[str, Any], list[Any]]:
    """One extractor at one keypoint budget: extraction, one pair, one query against 10."""
    extractor = make_extractor(FeaturesConfig(extractor=name, max_keypoints=n, device="cpu"))
    t_ext = interleaved(
        {
            "logproc": partial(extractor.extract, images[0]),
            "direct": direct_extract(extractor, images[0]),
        },
        repeats,
    )
    feats = [extractor.extract(im) for im in images[:11]]
    matcher = make_matcher(MatchingConfig(device="cpu"), name)
    a, b = feats[0], feats[1]
    t_match = interleaved(
        {"logproc": partial(matcher.match, a, b), "direct": direct_match(matcher, a, b)}, repeats
    )
    many: dict[str, Callable[[], Any]] = {"default": partial(matcher.match_many, a, feats[1:11])}
    if isinstance(matcher, GlueMatcher):
        padded = make_matcher(MatchingConfig(device="cpu", batch_size=10), name)
        many["padded_batch"] = partial(padded.match_many, a, feats[1:11])
    t_many = interleaved(many, max(2, repeats // 3))
    # the fastest call is the least disturbed by other processes on a shared machine
    ext_l, ext_d = min_ms(t_ext["logproc"]), min_ms(t_ext["direct"])
    mat_l, mat_d = min_ms(t_match["logproc"]), min_ms(t_match["direct"])
    many_ms = {k: round(min_ms(v) / 10, 2) for k, v in t_many.items()}
    entry = {
        "extractor": name,
        "matcher": matcher.name,
        "max_keypoints": n,
        "keypoints": [len(f) for f in feats[:2]],
        "matches": len(matcher.match(a, b)),
        "extract_ms": {
            "logproc": ext_l,
            "direct": ext_d,
            "overhead": round(ext_l / ext_d - 1, 4),
            "median_logproc": median_ms(t_ext["logproc"]),
            "median_direct": median_ms(t_ext["direct"]),
        },
        "match_pair_ms": {
            "logproc": mat_l,
            "direct": mat_d,
            "overhead": round(mat_l / mat_d - 1, 4),
            "median_logproc": median_ms(t_match["logproc"]),
            "median_direct": median_ms(t_match["direct"]),
        },
        "match_many_ms_per_pair": many_ms,
        "repeats": repeats,
    }
    row = [
        name,
        matcher.name,
        n,
        ext_l,
        ext_d,
        f"{100 * (ext_l / ext_d - 1):+.1f}%",
        mat_l,
        mat_d,
        f"{100 * (mat_l / mat_d - 1):+.1f}%",
        many_ms["default"],
        many_ms.get("padded_batch", "-"),
    ]
    return entry, row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    parser.add_argument(
        "--case", default="pool_survey", help="a 640x480 bench case (default pool_survey)"
    )
    parser.add_argument(
        "--repeats", type=int, default=0, help="timed calls per figure (default: by cost)"
    )
    parser.add_argument("--extractors", nargs="+", default=list(EXTRACTORS), choices=EXTRACTORS)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    bench = bench_dir(args.bench_dir)
    frames = read_frames(bench / args.case / "map.mcap", indices=range(12))
    images = [f.rgb() for f in frames]
    assert images[0].shape == (480, 640, 3), images[0].shape
    env = environment(args.threads)
    rows = []
    results: list[dict[str, Any]] = []
    for name in args.extractors:
        for n in (512, 1024):
            slow = name in ("aliked", "aliked-n16rot", "disk")
            repeats = args.repeats or (5 if name == "disk" else 8 if slow else 20)
            entry, row = measure(name, n, images, repeats)
            results.append(entry)
            rows.append(row)
            print(table([row], HEADER).splitlines()[-1], flush=True)
    print()
    print(table(rows, HEADER))
    env["load_average_at_end"] = [round(v, 2) for v in os.getloadavg()]
    write_results(
        args.out or RESULTS / "features_speed.json",
        {"case": args.case, "image_size": [640, 480], "environment": env, "results": results},
    )


HEADER = [
    "extractor",
    "matcher",
    "kpts",
    "ext ms",
    "kornia ms",
    "overhead",
    "match ms",
    "kornia ms",
    "overhead",
    "many/pair",
    "padded/pair",
]

if __name__ == "__main__":
    main()
