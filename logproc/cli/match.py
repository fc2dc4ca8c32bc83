"""``logproc match``: match frame pairs for inspection (matches, RANSAC inliers, timing).

``logproc match REC --frames I J`` (two frames of one recording), ``logproc match REC_A REC_B
--frames I J`` (frame I of A with frame J of B), ``logproc match REC --pairs PAIRS.txt``
(one ``I J`` pair of frame indices per line).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from logproc.cli._json import add_json_option, emit_json, to_stdout
from logproc.cli.features import add_extractor_options, add_reading_options, extractor_config_from
from logproc.errors import FeatureError

EXAMPLES = """\
  logproc match map.mcap --frames 0 5          # two frames of one recording
  logproc match map.mcap mission.mcap --frames 12 40 --model homography --json m.json
  logproc match map.mcap --pairs pairs.txt --extractor sift   # one "I J" per line
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recordings", type=Path, nargs="+", metavar="REC", help="one or two recordings")
    which = parser.add_mutually_exclusive_group()
    which.add_argument(
        "--frames", type=int, nargs=2, metavar=("I", "J"), help="frame indices (default: 0 1, or 0 0 for two recordings)"
    )
    which.add_argument("--pairs", type=Path, metavar="PAIRS.txt", help="one 'I J' pair of frame indices per line")
    add_extractor_options(parser)
    add_reading_options(parser)
    g = parser.add_argument_group("matching")
    g.add_argument("--matcher", default="auto", help="auto, lighterglue, lightglue or nn-mutual")
    g.add_argument("--min-score", type=float, default=0.1, help="glue matchers: minimum match probability")
    g.add_argument(
        "--model", choices=["fundamental", "homography"], default="fundamental", help="RANSAC model for the inlier count"
    )
    g.add_argument("--ransac-px", type=float, default=3.0, metavar="PX", help="RANSAC inlier threshold")
    add_json_option(parser, "the results")


def read_pairs(path: Path) -> list[tuple[int, int]]:
    """``I J`` per line; ``#`` starts a comment."""
    try:
        text = path.read_text()
    except OSError as err:
        raise FeatureError(f"cannot read the pairs file ({err.strerror})", path=path) from err
    pairs = []
    for number, line in enumerate(text.splitlines(), 1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        try:
            i, j = (int(v) for v in fields)
        except ValueError:
            raise FeatureError(
                f"line {number}: expected two frame indices 'I J', got {line.strip()!r}", path=path
            ) from None
        if i < 0 or j < 0:
            raise FeatureError(f"line {number}: frame indices must be >= 0", path=path)
        pairs.append((i, j))
    if not pairs:
        raise FeatureError("the pairs file lists no pairs", path=path)
    return pairs


def read_frames(path: Path, indices: set[int], args: argparse.Namespace) -> dict[int, NDArray[np.uint8]]:
    """The images of the frames at ``indices`` (reading stops after the last one)."""
    from logproc.io import open_recording

    images: dict[int, NDArray[np.uint8]] = {}
    with open_recording(path, camera_topic=args.camera_topic, every_nth=args.every_nth) as rec:
        for frame in rec.frames():
            if frame.index in indices:
                images[frame.index] = frame.image
                if len(images) == len(indices):
                    break
    missing = sorted(indices - set(images))
    if missing:
        raise FeatureError(
            f"the recording has no frame {missing[0]} ({len(images)} of the asked frames found)",
            path=path,
            hint="frame indices count from 0 after --every-nth",
        )
    return images


def ransac_inliers(
    pa: NDArray[np.float32], pb: NDArray[np.float32], model: str, threshold: float
) -> int:
    """Inliers of a fundamental matrix or homography fitted by RANSAC (seeded by OpenCV)."""
    import cv2

    needed = 8 if model == "fundamental" else 4
    if len(pa) < needed:
        return 0
    if model == "fundamental":
        _, mask = cv2.findFundamentalMat(pa, pb, cv2.FM_RANSAC, threshold, 0.999)
    else:
        _, mask = cv2.findHomography(pa, pb, cv2.RANSAC, threshold)
    return 0 if mask is None else int(np.count_nonzero(mask))


def run(args: argparse.Namespace) -> int:
    from logproc import files
    from logproc.frontend.config import MatchingConfig
    from logproc.frontend.features import make_extractor
    from logproc.frontend.matching import make_matcher, matched_keypoints

    recordings: Sequence[Path] = args.recordings
    if len(recordings) > 2:
        raise FeatureError(f"give one or two recordings, got {len(recordings)}")
    files.check_outputs([*recordings, args.pairs], files=[args.json], error=FeatureError)
    if args.pairs:
        pairs = read_pairs(args.pairs)
    elif args.frames:
        pairs = [(args.frames[0], args.frames[1])]
    else:
        pairs = [(0, 0)] if len(recordings) == 2 else [(0, 1)]
    path_a, path_b = recordings[0], recordings[-1]
    if len(recordings) == 2:
        images_a = read_frames(path_a, {i for i, _ in pairs}, args)
        images_b = read_frames(path_b, {j for _, j in pairs}, args)
    else:
        images_a = images_b = read_frames(path_a, {k for p in pairs for k in p}, args)

    config = extractor_config_from(args)
    extractor = make_extractor(config)
    matcher = make_matcher(MatchingConfig(matcher=args.matcher, min_score=args.min_score, device=args.device), extractor.name)
    features: dict[tuple[int, int], Any] = {}
    extract_s: list[float] = []

    def features_of(side: int, index: int) -> Any:
        key = (side if len(recordings) == 2 else 0, index)
        if key not in features:
            image = (images_a if key[0] == 0 else images_b)[index]
            start = time.perf_counter()
            features[key] = extractor.extract(image)
            extract_s.append(time.perf_counter() - start)
        return features[key]

    features_of(0, pairs[0][0])  # warm-up: the first call pays for lazy initialisation
    features.clear()
    extract_s.clear()
    results = []
    def say(text: str) -> None:  # bare --json: JSON on stdout replaces the text
        if not to_stdout(args.json):
            print(text)

    say(f"{config.label} + {matcher.name}, {args.model} RANSAC at {args.ransac_px:g} px")
    for i, j in pairs:
        fa, fb = features_of(0, i), features_of(1, j)
        start = time.perf_counter()
        matches = matcher.match(fa, fb)
        match_ms = 1000 * (time.perf_counter() - start)
        pa, pb = matched_keypoints(fa, fb, matches)
        inliers = ransac_inliers(pa, pb, args.model, args.ransac_px)
        results.append(
            {
                "frame_a": i,
                "frame_b": j,
                "keypoints_a": len(fa),
                "keypoints_b": len(fb),
                "matches": len(matches),
                "inliers": inliers,
                "match_ms": round(match_ms, 2),
            }
        )
        say(
            f"{i} {j}: keypoints {len(fa)}/{len(fb)}, matches {len(matches)}, inliers {inliers}, "
            f"match {match_ms:.1f} ms"
        )
    extract_ms = 1000 * float(np.mean(extract_s)) if extract_s else 0.0
    say(f"extraction {extract_ms:.1f} ms/frame over {len(extract_s)} frames")
    if args.json is not None:
        doc = {
            "recordings": [str(p) for p in recordings],
            "extractor": {"label": config.label, **config.to_dict()},
            "matcher": matcher.name,
            "model": args.model,
            "ransac_px": args.ransac_px,
            "extract_ms": round(extract_ms, 2),
            "pairs": results,
        }
        emit_json(args.json, json.dumps(doc, indent=2, sort_keys=True) + "\n")
    return 0
