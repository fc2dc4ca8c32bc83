"""Which map frames are matched, and their matches verified by the known poses (cached).

Pairs: each frame with its temporal neighbours, plus revisits chosen by global descriptor
among frames that look the same way. Matches are verified by the epipolar geometry of the
known poses and cached in ``MAP_DIR/cache/matches-<config>.h5``, so a rebuild reuses them.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from logproc.errors import MapError
from logproc.frontend.feature_cache import hdf5_open_hint
from logproc.frontend.features import Features
from logproc.frontend.matching import Matcher
from logproc.geometry import FloatArray
from logproc.mapping.store import MapFrame
from logproc.mapping.triangulation import fundamental_from_poses, sampson_error_px
from logproc.progress import Progress
from logproc.timings import Timings

IntArray = NDArray[np.int64]


def temporal_pairs(num_frames: int, neighbours: int) -> set[tuple[int, int]]:
    """Each frame with its ``neighbours`` nearest frames in time order (half before, half after)."""
    half = max(1, neighbours // 2)
    return {(i, j) for i in range(num_frames) for j in range(i + 1, min(num_frames, i + half + 1))}


def covisible_pairs(
    frames: Sequence[MapFrame],
    similarity: FloatArray,
    per_frame: int,
    exclude: set[tuple[int, int]],
    max_view_angle_deg: float = 60.0,
) -> set[tuple[int, int]]:
    """Revisits: for each frame, the most similar frames by global descriptor (``similarity``
    (N, N)) whose viewing directions differ by less than ``max_view_angle_deg``."""
    if per_frame <= 0 or len(frames) < 2:
        return set()
    axes = np.stack([f.world_from_cam.rotation[:, 2] for f in frames])
    cos_view = axes @ axes.T
    sim = np.where(cos_view >= np.cos(np.radians(max_view_angle_deg)), similarity, -np.inf)
    np.fill_diagonal(sim, -np.inf)
    out: set[tuple[int, int]] = set()
    for i in range(len(frames)):
        order = np.argsort(-sim[i])
        taken = 0
        for j in order:
            if not np.isfinite(sim[i, j]) or taken >= per_frame:
                break
            pair = (min(i, int(j)), max(i, int(j)))
            if pair not in exclude:
                out.add(pair)
                taken += 1
    return out


def verify_with_poses(
    matches: IntArray,
    feats_i: Features,
    feats_j: Features,
    frame_i: MapFrame,
    frame_j: MapFrame,
    max_error_px: float,
) -> IntArray:
    """Keep the matches (M, 2) whose epipolar (Sampson) error under the known poses is small."""
    if not len(matches):
        return matches
    F = fundamental_from_poses(frame_i.camera, frame_i.world_from_cam, frame_j.camera, frame_j.world_from_cam)
    xy_i = frame_i.camera.undistort_points(feats_i.keypoints[matches[:, 0]].astype(np.float64))
    xy_j = frame_j.camera.undistort_points(feats_j.keypoints[matches[:, 1]].astype(np.float64))
    keep = sampson_error_px(F, xy_i, xy_j) <= max_error_px
    return matches[keep]


def match_pairs(
    frames: Sequence[MapFrame],
    features: Sequence[Features],
    pairs: Sequence[tuple[int, int]],
    matcher: Matcher,
    *,
    max_epipolar_error_px: float,
    cache_path: Path,
    quiet: bool,
    timings: Timings,
) -> list[IntArray]:
    """Match and verify every pair (M_k, 2); finished pairs are kept in ``cache_path``
    (HDF5, one dataset per ``"<name_i>/<name_j>"``) and reused."""
    import h5py

    by_first: dict[int, list[int]] = {}
    for i, j in pairs:
        by_first.setdefault(i, []).append(j)
    result: dict[tuple[int, int], IntArray] = {}
    try:
        cache_path.parent.mkdir(parents=True, exist_ok=True)
        cache = h5py.File(cache_path, "a")
    except OSError as err:
        raise MapError(f"cannot open the match cache ({err})", path=cache_path,
                       hint=hdf5_open_hint(err, "it may be damaged: delete it, or rerun with --overwrite")) from err
    with cache, Progress("map: matching", total=len(pairs), unit="pairs", quiet=quiet) as progress:
        for i, partners in by_first.items():
            todo = []
            for j in partners:
                key = f"{frames[i].name}/{frames[j].name}"
                if key in cache:
                    result[(i, j)] = np.asarray(cache[key], dtype=np.int64).reshape(-1, 2)
                else:
                    todo.append(j)
            if todo:
                with timings.clock("matching"):
                    found = matcher.match_many(features[i], [features[j] for j in todo])
                for j, m in zip(todo, found, strict=True):
                    verified = verify_with_poses(
                        m.indices.astype(np.int64), features[i], features[j], frames[i], frames[j],
                        max_epipolar_error_px,
                    )
                    cache.create_dataset(f"{frames[i].name}/{frames[j].name}", data=verified)
                    result[(i, j)] = verified
                cache.flush()
            progress.advance(len(partners))
    return [result[p] for p in pairs]
