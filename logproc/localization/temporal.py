"""Temporal matching: frames that global matching could not localize borrow 2D-3D links from
the localized frames (anchors) in a sliding window of L frames around them.

A frame is matched with its nearest anchors in the window; each match that lands on an
anchor keypoint linked to a 3-D point gives the frame a correspondence. The map frames that
gave the window's anchors their inliers are matched too ("the map frames matched so far").
Frames reaching ``s`` inliers become anchors themselves; passes repeat until nothing changes
or the iteration limit. A frame is retried only when its set of window anchors changed. A
pose is kept only where the neighbours' motion puts it (:func:`logproc.localization.motion.jumps_away`).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence

import numpy as np

from logproc.frontend.matching import Matcher, Matches
from logproc.localization.config import GlobalMatchConfig, TemporalConfig
from logproc.localization.global_match import (
    match_map_frames,
    passes_ratio_guard,
    state_from_estimate,
)
from logproc.localization.mission_features import as_extracted
from logproc.localization.motion import jumps_away
from logproc.localization.pose_estimation import Correspondences, estimate_pose
from logproc.localization.state import FeatureSource, FrameState, QueryFrame
from logproc.mapping.store import Map
from logproc.records import LocalizationStatus


def window_anchors(index: int, states: Sequence[FrameState], window: int, limit: int) -> list[int]:
    """Localized frames within ``window // 2`` of ``index``, nearest first, at most ``limit``."""
    half = max(1, window // 2)
    lo, hi = max(0, index - half), min(len(states), index + half + 1)
    near = [a for a in range(lo, hi) if a != index and states[a].localized]
    near.sort(key=lambda a: (abs(a - index), a))
    return near[:limit]


def anchor_correspondences(query_matches: Matches, anchor: FrameState, query_keypoints: np.ndarray) -> Correspondences:
    """Links of the query through its matches with an anchor's linked keypoints."""
    m = query_matches.indices
    if not len(m) or not len(anchor.link_keypoint):
        return Correspondences.empty()
    lookup = np.full(int(max(m[:, 1].max(), anchor.link_keypoint.max())) + 1, -1, np.int64)
    lookup[anchor.link_keypoint] = np.arange(len(anchor.link_keypoint))
    k = lookup[m[:, 1]]
    ok = k >= 0
    q = m[ok, 0].astype(np.int64)
    return Correspondences(
        keypoint_idx=q,
        points_xy=query_keypoints[q].astype(np.float64),
        points_xyz=anchor.link_xyz[k[ok]],
        point_ids=anchor.link_point[k[ok]],
    )


def localize_from_neighbours(
    frame: QueryFrame,
    anchors: Sequence[int],
    states: Sequence[FrameState],
    source: FeatureSource,
    the_map: Map,
    matcher: Matcher,
    *,
    map_frames: int,
) -> tuple[Correspondences, np.ndarray, int, int]:
    """Links of a frame through anchors and their supporting map frames.

    Returns (correspondences, source map frame per link or -1, variant, number of matches)."""
    # the rotation most anchors were found in, among those the frame has features of
    usable = [a for a in anchors if source.has(frame.index, states[a].variant)] or list(anchors)
    variant = Counter(states[a].variant for a in usable).most_common(1)[0][0]
    same = [a for a in usable if states[a].variant == variant]
    query = source.features(frame.index, variant)
    all_matches = matcher.match_many(
        as_extracted(query, variant), [as_extracted(source.features(a, variant), variant) for a in same]
    )
    parts = [anchor_correspondences(m, states[a], query.keypoints) for a, m in zip(same, all_matches, strict=True)]
    sources = [np.full(len(p), -1, np.int64) for p in parts]
    support: Counter[int] = Counter()
    for a in same:
        support.update(states[a].map_support)
    chosen = [j for j, _ in support.most_common(map_frames)]
    if chosen:
        corr_map, src_map = match_map_frames(query, the_map, chosen, matcher, variant=variant)
        parts.append(corr_map)
        sources.append(src_map)
    corr = Correspondences.concat(parts)
    src = np.concatenate(sources) if sources else np.zeros(0, np.int64)
    keep = corr.unique_index()
    return corr.select(keep), src[keep], variant, int(sum(len(m) for m in all_matches))


def temporal_match(
    frames: Sequence[QueryFrame],
    states: list[FrameState],
    source: FeatureSource,
    the_map: Map,
    matcher: Matcher,
    config: TemporalConfig,
    global_config: GlobalMatchConfig,
    *,
    map_frames: int = 3,
    max_jump_steps: float = 4.0,
    seed: int = 0,
    on_pass: Callable[[int, int, int], None] | None = None,
) -> int:
    """Run the passes in place on ``states``; returns how many frames were newly localized.

    A frame becomes an anchor under the anchors' rules (``s`` inliers, the inlier-ratio guard)
    and only where its neighbours' motion puts it (within ``max_jump_steps`` typical steps):
    borrowed links on repetitive ground can give a consistent registration a period off.

    ``on_pass(pass_index, newly_localized, still_failed)`` reports progress."""
    tried: dict[int, tuple[int, ...]] = {}
    total_new = 0
    for iteration in range(config.iterations):
        new = 0
        for frame in frames:
            i = frame.index
            if states[i].localized:
                continue
            anchors = window_anchors(i, states, config.window, config.max_anchors)
            key = tuple(sorted(anchors))
            if not anchors or tried.get(i) == key:
                continue
            tried[i] = key
            corr, src, variant, _ = localize_from_neighbours(
                frame, anchors, states, source, the_map, matcher,
                map_frames=map_frames
            )
            estimate = estimate_pose(corr, frame.camera, max_error_px=global_config.ransac_max_error_px, seed=seed)
            if estimate is None:
                continue
            if (
                estimate.num_inliers >= global_config.min_inliers
                and passes_ratio_guard(estimate, global_config)
                and not jumps_away(i, states, estimate.world_from_cam.translation, max_jump_steps, config.window)
            ):
                states[i] = state_from_estimate(
                    estimate, corr, src, status=LocalizationStatus.TEMPORAL, stage="temporal", variant=variant, camera=frame.camera
                )
                new += 1
            else:
                states[i].best_failed_inliers = max(states[i].best_failed_inliers, estimate.num_inliers)
                states[i].stage = "temporal"
        total_new += new
        if on_pass is not None:
            on_pass(iteration, new, sum(not s.localized for s in states))
        if new == 0:
            break
    return total_new


def reinforce_anchors(
    frames: Sequence[QueryFrame],
    states: list[FrameState],
    source: FeatureSource,
    the_map: Map,
    matcher: Matcher,
    config: TemporalConfig,
    global_config: GlobalMatchConfig,
    *,
    max_jump_steps: float = 4.0,
    min_own_kept: float = 0.8,
    seed: int = 0,
) -> int:
    """Re-estimate, in place, each anchor with fewer than ``config.reinforce_below`` inliers
    from its own links plus those it borrows through its window's anchors (as a temporal
    frame would): a weak anchor, e.g. at the end of a murky pass, often sees map points that
    its own retrieved frames did not match. The new pose replaces the old one only when more
    links agree with it, under the anchors' guards, and when it keeps ``min_own_kept`` of the
    anchor's own links as inliers: borrowed links that outvote the anchor's own evidence (an
    aliased neighbour) never replace an accurate anchor. Returns how many anchors changed."""
    changed = 0
    for frame in frames:
        i = frame.index
        state = states[i]
        if state.status is not LocalizationStatus.ANCHOR or state.num_inliers >= config.reinforce_below:
            continue
        anchors = window_anchors(i, states, config.window, config.max_anchors)
        if not anchors:
            continue
        corr, src, variant, _ = localize_from_neighbours(
            frame, anchors, states, source, the_map, matcher, map_frames=config.map_frames
        )
        if variant != state.variant:
            continue
        own = Correspondences(state.link_keypoint, state.link_xy, state.link_xyz, state.link_point)
        both = Correspondences.concat([own, corr])
        both_src = np.concatenate([np.full(len(own), -1, np.int64), src])
        keep = both.unique_index()
        both, both_src = both.select(keep), both_src[keep]
        estimate = estimate_pose(both, frame.camera, max_error_px=global_config.ransac_max_error_px, seed=seed)
        if estimate is None or estimate.num_inliers <= state.num_inliers:
            continue
        own_rows = keep < len(own)
        if own_rows.any() and float(estimate.inliers[own_rows].mean()) < min_own_kept:
            continue
        if not passes_ratio_guard(estimate, global_config):
            continue
        if jumps_away(i, states, estimate.world_from_cam.translation, max_jump_steps, config.window):
            continue
        support = dict(state.map_support)
        states[i] = state_from_estimate(
            estimate, both, both_src, status=LocalizationStatus.ANCHOR, stage=state.stage, variant=variant, camera=frame.camera
        )
        for j, n in support.items():  # the map frames it was found with still support it
            states[i].map_support[j] = max(states[i].map_support.get(j, 0), n)
        changed += 1
    return changed
