"""Motion checks against the localized neighbours in time: a pose registered from borrowed
links (temporal matching, refinement) must lie where its neighbours' motion puts it, else it
is taken for aliasing (repetitive ground gives a consistent but shifted registration).

Each check looks at most ``reach`` frames to either side, so a mission of n frames costs
O(n · reach), not O(n²)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from logproc.geometry import FloatArray, rotation_angle_deg
from logproc.localization.state import FrameState
from logproc.records import LocalizationStatus


def _centre(state: FrameState) -> FloatArray:
    return state.cam_from_world.inverse().translation  # type: ignore[union-attr]


def expected_position(index: int, states: Sequence[FrameState], reach: int = 30) -> tuple[FloatArray, float] | None:
    """Camera centre (3,) predicted from the nearest localized frames on both sides (or one
    side, extrapolated) within ``reach`` frames, and the typical step length per frame there."""
    lo, hi = max(0, index - reach), min(len(states), index + reach + 1)
    loc = [i for i in range(lo, hi) if i != index and states[i].localized and states[i].cam_from_world is not None]
    if len(loc) < 2:
        return None
    centres = {i: _centre(states[i]) for i in loc}
    before = [i for i in loc if i < index]
    after = [i for i in loc if i > index]
    steps = [np.linalg.norm(centres[b] - centres[a]) / (b - a) for a, b in itertools.pairwise(loc)]
    step = float(np.median(steps))
    if before and after:
        a, b = before[-1], after[0]
        alpha = (index - a) / (b - a)
        return (1 - alpha) * centres[a] + alpha * centres[b], step
    side = before[-2:] if len(before) >= 2 else after[:2]
    if len(side) < 2:
        return None
    a, b = side
    velocity = (centres[b] - centres[a]) / (b - a)
    ref = b if before else a
    return centres[ref] + velocity * (index - ref), step


def distance_to_localized(index: int, states: Sequence[FrameState]) -> int:
    """Frames between ``index`` and the nearest other localized frame (len(states) when none is)."""
    for d in range(1, len(states)):
        if (index - d >= 0 and states[index - d].localized) or (
            index + d < len(states) and states[index + d].localized
        ):
            return d
    return len(states)


def jumps_away(
    index: int, states: Sequence[FrameState], centre_xyz: FloatArray, max_steps: float, reach: int = 30
) -> bool:
    """True when a camera centre (3,) for frame ``index`` lies more than ``max_steps`` typical
    steps (times the frames to the nearest localized one) from where the neighbours within
    ``reach`` frames put it. False when there is no prediction (fewer than two localized)."""
    predicted = expected_position(index, states, reach)
    if predicted is None:
        return False
    centre, step = predicted
    jump = float(np.linalg.norm(np.asarray(centre_xyz) - centre))
    return step > 0 and jump > max_steps * step * max(1, distance_to_localized(index, states))


def outlier_anchors(
    states: Sequence[FrameState], reach: int, *, max_rotation_deg: float = 45.0, max_steps: float = 4.0,
    min_shift: float = 0.05,
) -> list[int]:
    """Anchors that disagree with the anchors within ``reach`` frames on either side while
    those agree among themselves: aliased ground (a turned or shifted copy of the right place)
    gives an isolated anchor a confident, wrong pose.

    Two anchors ``gap`` frames apart agree when their rotations differ by at most
    ``max_rotation_deg`` and their camera centres by at most ``max_steps`` typical steps per
    frame of gap (the median step between consecutive neighbours), or ``min_shift`` times the
    median distance to their linked points when that is more (a camera that hardly moves). An
    anchor is an outlier when it agrees with fewer than half of its (at least two) neighbours
    and two of them agree with each other. All anchors are judged on the same poses."""
    anchors = [i for i, s in enumerate(states) if s.status is LocalizationStatus.ANCHOR and s.cam_from_world is not None]
    if len(anchors) < 3:
        return []
    poses = {i: states[i].cam_from_world.inverse() for i in anchors}  # type: ignore[union-attr]
    depth = {
        i: float(np.median(np.linalg.norm(states[i].link_xyz - poses[i].translation, axis=1))) if len(states[i].link_xyz) else 0.0
        for i in anchors
    }

    def agree(a: int, b: int, step: float) -> bool:
        pa, pb = poses[a], poses[b]
        if rotation_angle_deg(pa.rotation @ pb.rotation.T) > max_rotation_deg:
            return False
        allowed = max(max_steps * step * abs(a - b), min_shift * min(depth[a], depth[b]))
        return float(np.linalg.norm(pa.translation - pb.translation)) <= allowed

    out = []
    for k, i in enumerate(anchors):
        near = [j for j in anchors[max(0, k - reach) : k + reach + 1] if j != i and abs(j - i) <= reach]
        if len(near) < 2:
            continue
        step = float(np.median([np.linalg.norm(poses[b].translation - poses[a].translation) / (b - a) for a, b in itertools.pairwise(near)]))
        if 2 * sum(agree(i, j, step) for j in near) >= len(near):
            continue
        if any(agree(a, b, step) for a, b in itertools.combinations(near, 2)):
            out.append(i)
    return out
