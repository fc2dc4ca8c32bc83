"""Global matching: retrieve map frames, match, lift to 2D-3D, PnP. Frames that reach the
inlier threshold ``s`` become anchors."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from logproc.frontend.features import Features
from logproc.frontend.matching import Matcher, Matches
from logproc.geometry import Camera
from logproc.localization.config import GlobalMatchConfig
from logproc.localization.mission_features import as_extracted
from logproc.localization.pose_estimation import (
    Correspondences,
    PoseEstimate,
    estimate_pose,
    pose_covariance,
)
from logproc.localization.state import FeatureSource, FrameState, QueryFrame
from logproc.mapping.store import Map
from logproc.records import LocalizationStatus


def map_correspondences(
    query: Features, the_map: Map, map_index: int, matches: Matches
) -> Correspondences:
    """2D-3D links of the query through matches with map frame ``map_index``."""
    m = matches.indices
    if not len(m):
        return Correspondences.empty()
    point = the_map.point_index[map_index][m[:, 1]]
    ok = point >= 0
    q = m[ok, 0]
    return Correspondences(
        keypoint_idx=q.astype(np.int64),
        points_xy=query.keypoints[q].astype(np.float64),
        points_xyz=the_map.points_xyz[point[ok]],
        point_ids=point[ok].astype(np.int64),
    )


def state_from_estimate(
    estimate: PoseEstimate,
    corr: Correspondences,
    sources: NDArray[np.int64],
    *,
    status: LocalizationStatus,
    stage: str,
    variant: int,
    camera: Camera | None = None,
) -> FrameState:
    """A localized state; its links are the inlier correspondences (one per keypoint).

    ``sources`` (M,) tells for each correspondence the map frame it came through (-1: none);
    with the frame's ``camera``, the pose's covariance comes from the inlier links."""
    inl = np.flatnonzero(estimate.inliers)
    keep = estimate.inlier_links(corr)
    support: dict[int, int] = {}
    for s in sources[inl]:
        if s >= 0:
            support[int(s)] = support.get(int(s), 0) + 1
    return FrameState(
        status=status,
        stage=stage,
        cam_from_world=estimate.cam_from_world,
        num_inliers=estimate.num_inliers,
        num_matches=estimate.num_matches,
        variant=variant,
        link_keypoint=corr.keypoint_idx[keep],
        link_point=corr.point_ids[keep],
        link_xyz=corr.points_xyz[keep],
        link_xy=corr.points_xy[keep],
        map_support=support,
        covariance=pose_covariance(camera, estimate.cam_from_world, corr.points_xy[keep], corr.points_xyz[keep])
        if camera is not None
        else None,
    )


def match_map_frames(
    query: Features,
    the_map: Map,
    map_indices: Sequence[int],
    matcher: Matcher,
    *,
    triangulated_only: bool = False,
    variant: int = 0,
) -> tuple[Correspondences, NDArray[np.int64]]:
    """Match the query (features of rotation ``variant``) with map frames; links and, per
    link, the map frame it came through. ``triangulated_only``: the map frames' keypoints
    without a 3-D point are left out of the matching (a fraction of the matcher's work; their
    matches could not become links)."""
    if not map_indices:
        return Correspondences.empty(), np.zeros(0, np.int64)
    matched = as_extracted(query, variant)
    if triangulated_only:
        subsets = [the_map.triangulated(j) for j in map_indices]
        all_matches = matcher.match_many(matched, [f for f, _ in subsets])
        all_matches = [m.reindexed(index) for m, (_, index) in zip(all_matches, subsets, strict=True)]
    else:
        all_matches = matcher.match_many(matched, [the_map.features[j] for j in map_indices])
    parts, sources = [], []
    for j, matches in zip(map_indices, all_matches, strict=True):
        c = map_correspondences(query, the_map, j, matches)
        parts.append(c)
        sources.append(np.full(len(c), j, np.int64))
    corr = Correspondences.concat(parts)
    src = np.concatenate(sources) if sources else np.zeros(0, np.int64)
    return corr, src


def merged_links(
    parts: Sequence[Correspondences], sources: Sequence[NDArray[np.int64]]
) -> tuple[Correspondences, NDArray[np.int64]]:
    """The links of several matched map frames with their source frames, each (keypoint,
    point) pair once."""
    corr = Correspondences.concat(list(parts))
    src = np.concatenate(sources) if sources else np.zeros(0, np.int64)
    keep = corr.unique_index()
    return corr.select(keep), src[keep]


def covisibility_clusters(map_indices: Sequence[int], the_map: Map, min_shared: int = 5) -> list[list[int]]:
    """The map frames ``map_indices`` grouped into connected components of frames that share
    at least ``min_shared`` map points (hloc's covisibility clustering)."""
    points = {j: set(the_map.point_index[j][the_map.point_index[j] >= 0].tolist()) for j in map_indices}
    parent = {j: j for j in map_indices}

    def root(j: int) -> int:
        while parent[j] != j:
            parent[j] = parent[parent[j]]
            j = parent[j]
        return j

    frames = list(dict.fromkeys(map_indices))
    for a_pos, a in enumerate(frames):
        for b in frames[a_pos + 1 :]:
            if root(a) != root(b) and len(points[a] & points[b]) >= min_shared:
                parent[root(a)] = root(b)
    groups: dict[int, list[int]] = {}
    for j in frames:
        groups.setdefault(root(j), []).append(j)
    return list(groups.values())


def _estimate(
    corr: Correspondences,
    src: NDArray[np.int64],
    frame: QueryFrame,
    the_map: Map,
    config: GlobalMatchConfig,
    seed: int,
) -> tuple[PoseEstimate | None, Correspondences, NDArray[np.int64]]:
    """PnP on all links, or with covisibility clustering on each cluster's links (the cluster
    with most inliers wins): on repetitive ground, wrong retrievals then cannot outvote or
    dilute the right place."""
    if not config.covisibility_clustering:
        return estimate_pose(corr, frame.camera, max_error_px=config.ransac_max_error_px, seed=seed), corr, src
    best: tuple[PoseEstimate | None, Correspondences, NDArray[np.int64]] = (None, corr, src)
    for cluster in covisibility_clusters(sorted({int(j) for j in src if j >= 0}), the_map):
        keep = np.isin(src, cluster)
        if keep.sum() < max(6, config.min_inliers // 2):
            continue  # a cluster this small cannot give an anchor: spare the RANSAC
        c, s = corr.select(keep), src[keep]
        estimate = estimate_pose(c, frame.camera, max_error_px=config.ransac_max_error_px, seed=seed)
        if estimate is not None and (best[0] is None or estimate.num_inliers > best[0].num_inliers):
            best = (estimate, c, s)
    return best


def passes_ratio_guard(estimate: PoseEstimate, config: GlobalMatchConfig) -> bool:
    """The anchors' aliasing guard: the pose explains at least ``min_inlier_ratio`` of its
    2D-3D matches (a pose a tile period off on repetitive ground explains few)."""
    return estimate.num_inliers / max(1, estimate.num_matches) >= config.min_inlier_ratio


def global_match(
    frame: QueryFrame,
    source: FeatureSource,
    variant_scores: Mapping[int, tuple[NDArray[np.int64], NDArray[np.float32]]],
    the_map: Map,
    matcher: Matcher,
    config: GlobalMatchConfig,
    *,
    seed: int = 0,
    prior: Sequence[int] = (),
) -> FrameState:
    """Localize one frame against the map.

    ``variant_scores[v]`` = (retrieved map frame indices (k,), similarities (k,)) for the
    frame's rotation variant ``v``. Variants are tried best retrieval score first, until one
    reaches ``config.min_inliers``; the best attempt is kept. Retrieved frames are matched
    ``config.match_batch`` at a time (0: all at once); matching stops early once the pose has
    ``config.early_stop_inliers`` inliers (0: never), and a variant is given up once its links
    per matched frame fall below ``config.min_links_per_frame``. A frame that does not reach the
    threshold is FAILED (its best inlier count is kept for diagnostics, its pose is not).
    ``prior``: map frames matched before the retrieved ones (each once), e.g. those that
    supported the frame before.
    """
    order = sorted(variant_scores, key=lambda v: -float(np.max(variant_scores[v][1], initial=-np.inf)))
    best: FrameState | None = None
    for variant in order:
        retrieved = list(dict.fromkeys([*prior, *(int(j) for j in variant_scores[variant][0])]))
        query = source.features(frame.index, variant)
        batch = config.match_batch if config.match_batch > 0 else max(1, len(retrieved))
        parts: list[Correspondences] = []
        sources: list[NDArray[np.int64]] = []
        for start in range(0, len(retrieved), batch):
            c, s = match_map_frames(
                query, the_map, retrieved[start : start + batch], matcher,
                triangulated_only=config.map_keypoints == "triangulated", variant=variant,
            )
            parts.append(c)
            sources.append(s)
            corr, src = merged_links(parts, sources)
            last = start + batch >= len(retrieved)
            matched = min(start + batch, len(retrieved))
            hopeless = len(corr) < config.min_links_per_frame * matched
            if hopeless and not last:
                if best is None:
                    best = FrameState(stage="global_match", num_matches=len(corr), variant=variant)
                break  # this variant gives too few links to ever make an anchor
            if not last and (config.early_stop_inliers <= 0 or len(corr) < config.early_stop_inliers):
                continue  # not enough links yet to possibly stop early
            estimate, used, used_src = _estimate(corr, src, frame, the_map, config, seed)
            if estimate is None:
                continue
            confident = config.early_stop_inliers > 0 and estimate.num_inliers >= config.early_stop_inliers
            if not (last or confident):
                continue
            if estimate.num_inliers >= config.min_inliers and passes_ratio_guard(estimate, config):
                return state_from_estimate(
                    estimate, used, used_src, status=LocalizationStatus.ANCHOR, stage="global_match", variant=variant, camera=frame.camera
                )
            if best is None or estimate.num_inliers > best.best_failed_inliers:
                best = FrameState(
                    stage="global_match",
                    num_matches=estimate.num_matches,
                    variant=variant,
                    best_failed_inliers=estimate.num_inliers,
                )
    return best if best is not None else FrameState(stage="global_match")
