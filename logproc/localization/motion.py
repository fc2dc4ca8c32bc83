"""Motion checks against the localized neighbours in time: a pose registered from borrowed
links (temporal matching, refinement) must lie where its neighbours' motion puts it, else it
is taken for aliasing (repetitive ground gives a consistent but shifted registration).

Each check looks at most ``reach`` frames to either side, so a mission of n frames costs
O(n · reach), not O(n²)."""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence

import numpy as np

from logproc.geometry import FloatArray, rotation_angle_deg
from logproc.localization.state import FrameState, judged_frames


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


def outlier_poses(
    states: Sequence[FrameState], reach: int, *, anchors_only: bool = False, max_run: int = 4,
    max_steps: float = 4.0, min_shift: float = 0.1, max_turn_deg: float = 10.0,
) -> list[int]:
    """Localized frames (``anchors_only``: anchors) in short runs whose poses break a motion
    that the poses around them keep: aliased ground (a turned or shifted copy of the right
    place) gives a few frames confident, wrong poses.

    Two poses ``gap`` frames apart agree when their camera centres differ by at most ``gap``
    typical steps plus a slack of ``max_steps`` typical steps (or ``min_shift`` times the
    median distance to the linked points, when more), and their rotations by at most ``gap``
    typical turns plus ``max_turn_deg``; typical: the median per frame between consecutive
    judged frames within ``reach`` frames. A run of at most ``max_run`` judged frames is an
    outlier when the judged frames before and after it agree (at most ``reach`` frames apart,
    one of them with its other neighbour too), the motion around it is smooth (steps per
    frame within 3x their median), and each of its frames lies off the motion interpolated
    between them (its centre by more than a typical step, or ``min_shift`` times the distance
    to its points, or its rotation turned away from both); at either end of the mission, when
    the frames on its one side agree in a chain of more than twice its length and none of it
    agrees with the first of them. A mission whose frames jump between views (no smooth
    motion) loses nothing. All runs are judged on the same poses."""
    judged = judged_frames(states, anchors_only=anchors_only)
    n = len(judged)
    if n < 3:
        return []
    poses = [states[i].cam_from_world.inverse() for i in judged]  # type: ignore[union-attr]
    depth = [
        float(np.median(np.linalg.norm(states[i].link_xyz - poses[k].translation, axis=1))) if len(states[i].link_xyz) else np.nan
        for k, i in enumerate(judged)
    ]

    def shift(a: int, b: int) -> float:
        return float(np.linalg.norm(poses[a].translation - poses[b].translation))

    def turn(a: int, b: int) -> float:
        return rotation_angle_deg(poses[a].rotation @ poses[b].rotation.T)

    steps = np.array([shift(k, k + 1) / (judged[k + 1] - judged[k]) for k in range(n - 1)])
    turns = np.array([turn(k, k + 1) / (judged[k + 1] - judged[k]) for k in range(n - 1)])
    frame = np.asarray(judged)
    lo = np.searchsorted(frame, frame - reach, side="left")
    hi = np.searchsorted(frame, frame + reach, side="right")
    # typical step and turn per frame around each judged frame: consecutive pairs within reach
    pairs = [(min(int(lo[k]), n - 2), max(min(int(lo[k]), n - 2) + 1, int(hi[k]) - 1)) for k in range(n)]
    typical = [(float(np.median(steps[a:b])), float(np.median(turns[a:b]))) for a, b in pairs]

    def floor(positions: Iterable[int]) -> float:
        """``min_shift`` x the median distance to the linked points of these judged frames."""
        near = [depth[k] for k in positions if np.isfinite(depth[k])]
        return min_shift * float(np.median(near)) if near else 0.0

    def motion(a: int, b: int) -> tuple[float, float]:
        """The typical step and turn per frame around judged positions a and b (the larger)."""
        return max(typical[a][0], typical[b][0]), max(typical[a][1], typical[b][1])

    def agree(a: int, b: int) -> bool:
        """Judged positions a < b."""
        gap = judged[b] - judged[a]
        step, turning = motion(a, b)
        slack = max(max_steps * step, floor(range(a, b + 1)))
        return shift(a, b) <= step * gap + slack and turn(a, b) <= turning * gap + max_turn_deg

    link = [judged[k + 1] - judged[k] <= reach and agree(k, k + 1) for k in range(n - 1)]

    def smooth(first: int, stop: int) -> bool:
        """The steps per frame between the judged frames within reach of positions
        first..stop-1 (the run left out) vary little: their motion can be interpolated."""
        ctx = [*range(int(lo[first]), first), *range(stop, int(hi[stop - 1]))]
        rates = [shift(a, b) / (judged[b] - judged[a]) for a, b in itertools.pairwise(ctx)]
        return len(rates) >= 2 and max(rates) <= 3 * float(np.median(rates)) + floor(ctx)

    def off_course(r: int, before: int, after: int) -> bool:
        """Frame r lies off the motion interpolated between the frames before and after it:
        its centre by more than a typical step (or ``min_shift`` x the distance to its points),
        or its rotation turned away from both."""
        alpha = (judged[r] - judged[before]) / (judged[after] - judged[before])
        predicted = (1 - alpha) * poses[before].translation + alpha * poses[after].translation
        step, turning = motion(before, after)
        if float(np.linalg.norm(poses[r].translation - predicted)) > step + floor((before, r, after)):
            return True
        return all(turn(r, o) > turning * abs(judged[r] - judged[o]) + max_turn_deg for o in (before, after))

    def chained(start: int, direction: int, length: int) -> bool:
        """At least ``length`` judged frames chain (agree one to the next) from ``start`` in
        ``direction``; the walk stops there, so a long, consistent mission costs O(n)."""
        k = start
        for _ in range(length - 1):
            if not (0 <= k + direction < n and link[min(k, k + direction)]):
                return False
            k += direction
        return True

    out: set[int] = set()
    for m in range(1, max_run + 1):
        for k in range(n - m + 1):
            run, before, after = range(k, k + m), k - 1, k + m
            if before >= 0 and after < n:
                if judged[after] - judged[before] > reach or not agree(before, after):
                    continue
                if not (chained(before, -1, 2) or chained(after, 1, 2)) or not smooth(k, k + m):
                    continue
                if not all(off_course(r, before, after) for r in run):
                    continue
            elif after < n:
                if judged[after] - judged[k + m - 1] > reach or not chained(after, 1, 2 * m + 1):
                    continue
                if any(agree(r, after) for r in run):
                    continue
            elif before >= 0:
                if judged[k] - judged[before] > reach or not chained(before, -1, 2 * m + 1):
                    continue
                if any(agree(before, r) for r in run):
                    continue
            else:
                continue
            out.update(judged[r] for r in run)
    return sorted(out)
