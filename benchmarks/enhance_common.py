"""Shared parts of the enhance benchmarks: bench paths, frame loading, inlier evaluation.

Inliers are counted with the pipeline's own inference front end (``logproc.frontend.features``
XFeat, ``logproc.frontend.matching`` LighterGlue, the same for every method):

- real pairs: neighbouring frames (i, i + gap) of a recording; inliers of a fundamental-matrix
  RANSAC (OpenCV USAC_MAGSAC, 1.5 px);
- homography pairs: two seeded views of a frame related by a known homography, without black
  borders (``logproc.frontend.enhance.validation.random_view_pair``); inliers of a homography RANSAC (3 px) and ``correct`` =
  matches within 3 px of the true homography.

Both images of a pair go through the same enhancer.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from logproc.frontend.enhance.validation import (
    InferenceFrontEnd,
    fundamental_inliers,
    homography_correct,
    homography_inliers,
    make_inference_front_end,
    random_view_pair,
)

Image = NDArray[np.uint8]
DEFAULT_BENCH = Path(__file__).resolve().parents[2] / "shared" / "bench"
RESULTS = Path(__file__).resolve().parent / "results"


def bench_dir(cli_value: str | None) -> Path:
    """``--bench-dir`` > ``LOGPROC_BENCH_DIR`` > ``../shared/bench``."""
    if cli_value:
        return Path(cli_value)
    env = os.environ.get("LOGPROC_BENCH_DIR")
    return Path(env) if env else DEFAULT_BENCH


def load_frames(path: str | Path, max_frames: int | None = None) -> list[Image]:
    """RGB frames of a recording (evenly subsampled to ``max_frames``)."""
    return load_posed_frames(path, None, max_frames)[0]


def load_posed_frames(
    path: str | Path, gt_tum: str | Path | None, max_frames: int | None = None
) -> tuple[list[Image], list[Any] | None, Any]:
    """RGB frames, their GT ``world_from_cam`` (from a TUM file, by stamp) and the camera."""
    from logproc.io import open_recording, read_tum

    with open_recording(path) as rec:
        frames = list(rec.frames())
    if max_frames is not None and len(frames) > max_frames:
        keep = np.linspace(0, len(frames) - 1, max_frames).round().astype(int)
        frames = [frames[i] for i in keep]
    poses = None
    if gt_tum is not None:
        by_stamp = {s.stamp_ns: s.parent_from_child for s in read_tum(gt_tum)}
        poses = [by_stamp.get(f.stamp_ns) for f in frames]
    return [f.rgb() for f in frames], poses, frames[0].camera


def make_front_end(max_keypoints: int = 1024) -> InferenceFrontEnd:
    return make_inference_front_end("xfeat", max_keypoints)


def epipolar_correct(
    p0: NDArray[np.float32],
    p1: NDArray[np.float32],
    camera: Any,
    world_from_cam0: Any,
    world_from_cam1: Any,
    threshold_px: float = 2.0,
) -> int:
    """Matches whose Sampson distance to the ground-truth epipolar geometry is < threshold."""
    if len(p0) == 0:
        return 0
    dist = np.asarray(camera.distortion, np.float64) if camera.has_distortion else None
    k = camera.K
    x0 = cv2.undistortPoints(p0.reshape(-1, 1, 2).astype(np.float64), k, dist).reshape(-1, 2)
    x1 = cv2.undistortPoints(p1.reshape(-1, 1, 2).astype(np.float64), k, dist).reshape(-1, 2)
    rel = world_from_cam1.inverse() @ world_from_cam0  # cam1_from_cam0
    t = rel.translation
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    essential = tx @ rel.rotation
    h0 = np.column_stack([x0, np.ones(len(x0))])
    h1 = np.column_stack([x1, np.ones(len(x1))])
    ex0 = h0 @ essential.T
    etx1 = h1 @ essential
    num = np.sum(h1 * ex0, axis=1) ** 2
    den = ex0[:, 0] ** 2 + ex0[:, 1] ** 2 + etx1[:, 0] ** 2 + etx1[:, 1] ** 2
    sampson = np.sqrt(num / np.maximum(den, 1e-18)) * camera.fx  # normalized -> pixels
    return int((sampson < threshold_px).sum())


def evaluate(
    frames: Sequence[Image],
    enhance: Callable[[Image], Image],
    front: InferenceFrontEnd,
    *,
    poses: Sequence[Any] | None = None,
    camera: Any = None,
    gap: int = 1,
    max_pairs: int = 24,
    seed: int = 0,
) -> dict[str, float]:
    """Mean matches / inliers on real neighbouring pairs and on homography pairs.

    With GT ``poses`` (world_from_cam per frame) and ``camera``, ``real_correct`` counts the
    matches consistent with the true epipolar geometry (Sampson distance < 2 px).
    """
    enhanced = [enhance(f) for f in frames]
    starts = np.linspace(0, len(frames) - 1 - gap, min(max_pairs, len(frames) - gap))
    real_inl, real_matches, real_correct = [], [], []
    for i in starts.round().astype(int):
        p0, p1 = front.matched(enhanced[i], enhanced[i + gap])
        real_matches.append(len(p0))
        real_inl.append(fundamental_inliers(p0, p1))
        if poses is not None and poses[i] is not None and poses[i + gap] is not None:
            real_correct.append(epipolar_correct(p0, p1, camera, poses[i], poses[i + gap]))
    rng = np.random.default_rng(seed)
    h_inl, h_correct, h_matches = [], [], []
    picks = np.linspace(0, len(frames) - 1, min(max_pairs, len(frames))).round().astype(int)
    for i in picks:
        view0, view1, homography = random_view_pair(frames[i], rng)
        p0, p1 = front.matched(enhance(view0), enhance(view1))
        h_matches.append(len(p0))
        h_inl.append(homography_inliers(p0, p1))
        h_correct.append(homography_correct(p0, p1, homography))
    out = {
        "real_pairs": float(len(real_inl)),
        "real_matches": float(np.mean(real_matches)) if real_matches else 0.0,
        "real_inliers": float(np.mean(real_inl)) if real_inl else 0.0,
        "homography_pairs": float(len(h_inl)),
        "homography_matches": float(np.mean(h_matches)),
        "homography_inliers": float(np.mean(h_inl)),
        "homography_correct": float(np.mean(h_correct)),
    }
    if real_correct:
        out["real_correct"] = float(np.mean(real_correct))
    return out


def write_result(name: str, payload: dict[str, Any]) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / name
    path.write_text(json.dumps(payload, indent=2, sort_keys=True) + "\n")
    return path
