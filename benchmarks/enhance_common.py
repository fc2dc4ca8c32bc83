"""Shared parts of the enhance benchmarks: bench paths, frame loading, inlier evaluation.

Inliers are counted with the pipeline's own inference front end (``logproc.stages.features``
XFeat, ``logproc.stages.matching`` LighterGlue, the same for every method):

- real pairs: neighbouring frames (i, i + gap) of a recording; inliers of a fundamental-matrix
  RANSAC (OpenCV USAC_MAGSAC, 1.5 px);
- homography pairs: a frame and its seeded random perspective warp; inliers of a homography
  RANSAC (3 px) and ``correct`` = matches within 3 px of the true homography.

Both images of a pair go through the same enhancer.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

Image = NDArray[np.uint8]
DEFAULT_BENCH = Path(__file__).resolve().parents[2] / "shared" / "bench"
RESULTS = Path(__file__).resolve().parent / "results"


def bench_dir(cli_value: str | None) -> Path:
    """``--bench-dir`` > ``LOGPROC_BENCH_DIR`` > ``../shared/bench``."""
    if cli_value:
        return Path(cli_value)
    env = os.environ.get("LOGPROC_BENCH_DIR")
    return Path(env) if env else DEFAULT_BENCH


def load_frames(path: Path, max_frames: int | None = None) -> list[Image]:
    """RGB frames of a recording (evenly subsampled to ``max_frames``)."""
    from logproc.io import open_recording

    with open_recording(path) as rec:
        images = [f.rgb() for f in rec.frames()]
    if max_frames is not None and len(images) > max_frames:
        keep = np.linspace(0, len(images) - 1, max_frames).round().astype(int)
        images = [images[i] for i in keep]
    return images


def random_warp(
    image: Image, rng: np.random.Generator, shift: float = 0.12
) -> tuple[Image, NDArray[np.float64]]:
    """A perspective warp of the whole image (corners moved by up to ``shift`` of the size)."""
    h, w = image.shape[:2]
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float32)
    moved = corners + rng.uniform(-shift, shift, (4, 2)).astype(np.float32) * [w, h]
    homography = cv2.getPerspectiveTransform(corners, moved.astype(np.float32))
    warped = cv2.warpPerspective(image, homography, (w, h), flags=cv2.INTER_LINEAR)
    return np.asarray(warped, np.uint8), np.asarray(homography, np.float64)


@dataclass
class FrontEnd:
    extractor: Any
    matcher: Any

    def matched(self, a: Image, b: Image) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        from logproc.stages.matching import matched_keypoints

        fa, fb = self.extractor.extract(a), self.extractor.extract(b)
        return matched_keypoints(fa, fb, self.matcher.match(fa, fb))


def make_front_end(max_keypoints: int = 1024) -> FrontEnd:
    from logproc.stages.features import ExtractorConfig, make_extractor
    from logproc.stages.matching import MatcherConfig, make_matcher

    extractor = make_extractor(ExtractorConfig("xfeat", max_keypoints=max_keypoints))
    return FrontEnd(extractor, make_matcher(MatcherConfig(), "xfeat"))


def fundamental_inliers(p0: NDArray[np.float32], p1: NDArray[np.float32]) -> int:
    if len(p0) < 8:
        return 0
    _, mask = cv2.findFundamentalMat(p0, p1, cv2.USAC_MAGSAC, 1.5, 0.999, 10000)
    return 0 if mask is None else int(mask.sum())


def homography_inliers(p0: NDArray[np.float32], p1: NDArray[np.float32]) -> int:
    if len(p0) < 4:
        return 0
    _, mask = cv2.findHomography(p0, p1, cv2.USAC_MAGSAC, 3.0)
    return 0 if mask is None else int(mask.sum())


def evaluate(
    frames: Sequence[Image],
    enhance: Callable[[Image], Image],
    front: FrontEnd,
    *,
    gap: int = 1,
    max_pairs: int = 24,
    seed: int = 0,
) -> dict[str, float]:
    """Mean matches / inliers on real neighbouring pairs and on homography pairs."""
    enhanced = [enhance(f) for f in frames]
    starts = np.linspace(0, len(frames) - 1 - gap, min(max_pairs, len(frames) - gap))
    real_inl, real_matches = [], []
    for i in starts.round().astype(int):
        p0, p1 = front.matched(enhanced[i], enhanced[i + gap])
        real_matches.append(len(p0))
        real_inl.append(fundamental_inliers(p0, p1))
    rng = np.random.default_rng(seed)
    h_inl, h_correct, h_matches = [], [], []
    picks = np.linspace(0, len(frames) - 1, min(max_pairs, len(frames))).round().astype(int)
    for i in picks:
        warped, homography = random_warp(frames[i], rng)
        p0, p1 = front.matched(enhanced[i], enhance(warped))
        h_matches.append(len(p0))
        h_inl.append(homography_inliers(p0, p1))
        if len(p0):
            proj = cv2.perspectiveTransform(p0[None].astype(np.float64), homography)[0]
            h_correct.append(int((np.linalg.norm(proj - p1, axis=1) < 3.0).sum()))
        else:
            h_correct.append(0)
    return {
        "real_pairs": float(len(real_inl)),
        "real_matches": float(np.mean(real_matches)) if real_matches else 0.0,
        "real_inliers": float(np.mean(real_inl)) if real_inl else 0.0,
        "homography_pairs": float(len(h_inl)),
        "homography_matches": float(np.mean(h_matches)),
        "homography_inliers": float(np.mean(h_inl)),
        "homography_correct": float(np.mean(h_correct)),
    }


def write_result(name: str, payload: dict[str, Any]) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / name
    path.write_text(json.dumps(payload, indent=2, sort_keys=True) + "\n")
    return path
