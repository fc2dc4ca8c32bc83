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


class _Judge:
    """Agreement between the judged frames' poses (positions into ``judged``), as
    :func:`outlier_poses` defines it."""

    def __init__(
        self, states: Sequence[FrameState], judged: Sequence[int], reach: int, max_steps: float, min_shift: float,
        max_turn_deg: float,
    ) -> None:
        self.judged, self.max_steps, self.min_shift, self.max_turn_deg = list(judged), max_steps, min_shift, max_turn_deg
        n = len(judged)
        self.poses = [states[i].cam_from_world.inverse() for i in judged]  # type: ignore[union-attr]
        self.depth = [states[i].link_depth for i in judged]
        steps = np.array([self.shift(k, k + 1) / (judged[k + 1] - judged[k]) for k in range(n - 1)])
        turns = np.array([self.turn(k, k + 1) / (judged[k + 1] - judged[k]) for k in range(n - 1)])
        frame = np.asarray(judged)
        self.lo = np.searchsorted(frame, frame - reach, side="left")
        self.hi = np.searchsorted(frame, frame + reach, side="right")
        # typical step and turn per frame around each judged frame: consecutive pairs within reach
        pairs = [(min(int(self.lo[k]), n - 2), max(min(int(self.lo[k]), n - 2) + 1, int(self.hi[k]) - 1)) for k in range(n)]
        self.typical = [(float(np.median(steps[a:b])), float(np.median(turns[a:b]))) for a, b in pairs]
        self.turns = turns
        self.link = [judged[k + 1] - judged[k] <= reach and self.agree(k, k + 1) for k in range(n - 1)]

    def shift(self, a: int, b: int) -> float:
        return float(np.linalg.norm(self.poses[a].translation - self.poses[b].translation))

    def turn(self, a: int, b: int) -> float:
        return rotation_angle_deg(self.poses[a].rotation @ self.poses[b].rotation.T)

    def floor(self, positions: Iterable[int]) -> float:
        """``min_shift`` x the median distance to the linked points of these judged frames, or,
        where none has links of its own (the plane stage's poses), of the judged frames within
        reach of them: the ground is as far from them as from their neighbours."""
        positions = list(positions)
        near = [self.depth[k] for k in positions if np.isfinite(self.depth[k])]
        if not near and positions:
            around = range(int(self.lo[min(positions)]), int(self.hi[max(positions)]))
            near = [self.depth[k] for k in around if np.isfinite(self.depth[k])]
        return self.min_shift * float(np.median(near)) if near else 0.0

    def motion(self, a: int, b: int) -> tuple[float, float]:
        """The typical step and turn per frame around judged positions a and b (the larger)."""
        return max(self.typical[a][0], self.typical[b][0]), max(self.typical[a][1], self.typical[b][1])

    def turning_around(self, a: int, b: int) -> float:
        """The turn per frame of the motion around judged positions a < b: the lesser of the
        steps just before a and just after b (0 at either end). Consecutive judged frames may
        turn by that much: a turn that speeds up turns fast on both sides of its fastest step,
        while a wrong pose or a stretch placed wrongly breaks the turn on one side only.
        (Across a run of frames the typical turn still applies: a curve bridged by the fast
        steps at its ends would leave the frames between them off the interpolated motion.)"""
        if a < 1 or b + 1 >= len(self.judged):
            return 0.0
        return float(min(self.turns[a - 1], self.turns[b]))

    def agree(self, a: int, b: int) -> bool:
        """Judged positions a < b."""
        gap = self.judged[b] - self.judged[a]
        step, turning = self.motion(a, b)
        if b == a + 1:
            turning = max(turning, self.turning_around(a, b))
        slack = max(self.max_steps * step, self.floor(range(a, b + 1)))
        return self.shift(a, b) <= step * gap + slack and self.turn(a, b) <= turning * gap + self.max_turn_deg

    def smooth(self, positions: Sequence[int]) -> bool:
        """The steps per frame between these judged positions (in order) vary little: their
        motion can be interpolated."""
        rates = [self.shift(a, b) / (self.judged[b] - self.judged[a]) for a, b in itertools.pairwise(positions)]
        return len(rates) >= 2 and max(rates) <= 3 * float(np.median(rates)) + self.floor(positions)

    def chained(self, start: int, direction: int, length: int) -> bool:
        """At least ``length`` judged frames chain (agree one to the next) from ``start`` in
        ``direction``; the walk stops there, so a long, consistent mission costs O(n)."""
        k = start
        for _ in range(length - 1):
            if not (0 <= k + direction < len(self.judged) and self.link[min(k, k + direction)]):
                return False
            k += direction
        return True

    def off_course(self, r: int, before: int, after: int) -> bool:
        """Frame r lies off the motion interpolated between the frames before and after it:
        its centre by more than a typical step (or ``min_shift`` x the distance to its points),
        or its rotation turned away from both."""
        alpha = (self.judged[r] - self.judged[before]) / (self.judged[after] - self.judged[before])
        predicted = (1 - alpha) * self.poses[before].translation + alpha * self.poses[after].translation
        step, turning = self.motion(before, after)
        if float(np.linalg.norm(self.poses[r].translation - predicted)) > step + self.floor((before, r, after)):
            return True
        return all(
            self.turn(r, o) > turning * abs(self.judged[r] - self.judged[o]) + self.max_turn_deg for o in (before, after)
        )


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
    judged frames within ``reach`` frames (consecutive judged frames may also turn as fast as
    the steps just outside them both do: a turn that speeds up). A run of at most ``max_run``
    judged frames is an outlier when the judged frames before and after it agree (at most
    ``reach`` frames apart, one of them with its other neighbour too), the motion around it is
    smooth (steps per frame within 3x their median), and each of its frames lies off the
    motion interpolated between them (its centre by more than a typical step, or
    ``min_shift`` times the distance to its points, or to its neighbours' when it has no links
    of its own, or its rotation turned away from both); at either end of the mission, when the
    frames on its one side agree in a chain of more than twice its length and none of it agrees
    with the first of them. A mission whose frames jump between views (no smooth motion) loses
    nothing. All runs are judged on the same poses."""
    judged = judged_frames(states, anchors_only=anchors_only)
    n = len(judged)
    if n < 3:
        return []
    j = _Judge(states, judged, reach, max_steps, min_shift, max_turn_deg)
    out: set[int] = set()
    for m in range(1, max_run + 1):
        for k in range(n - m + 1):
            run, before, after = range(k, k + m), k - 1, k + m
            if before >= 0 and after < n:
                if judged[after] - judged[before] > reach or not j.agree(before, after):
                    continue
                if not (j.chained(before, -1, 2) or j.chained(after, 1, 2)):
                    continue
                if not j.smooth([*range(int(j.lo[k]), k), *range(k + m, int(j.hi[k + m - 1]))]):
                    continue
                if not all(j.off_course(r, before, after) for r in run):
                    continue
            elif after < n:
                if judged[after] - judged[k + m - 1] > reach or not j.chained(after, 1, 2 * m + 1):
                    continue
                if any(j.agree(r, after) for r in run):
                    continue
            elif before >= 0:
                if judged[k] - judged[before] > reach or not j.chained(before, -1, 2 * m + 1):
                    continue
                if any(j.agree(before, r) for r in run):
                    continue
            else:
                continue
            out.update(judged[r] for r in run)
    return sorted(out)


def conflicting_stretches(
    states: Sequence[FrameState], reach: int, *, min_length: int = 5, max_steps: float = 4.0,
    min_shift: float = 0.1, max_turn_deg: float = 10.0,
) -> list[int]:
    """Localized frames of long stretches that contradict each other.

    A stretch: judged frames in a row that agree one to the next (as :func:`outlier_poses`
    judges them), at least ``min_length`` of them, moving smoothly. Two stretches at most
    ``reach`` frames apart that do not agree where one ends and the next begins cannot both
    be right: ground copied elsewhere (a repeated patch of a mosaic floor) can place a whole
    stretch consistently, and wrongly, which no short-run check sees. Where the stretch beyond
    one of them agrees with the other across it, that one is the odd one out; else the map
    decides: the stretch whose anchors have fewer inliers in all goes (both, on a tie).
    Contradictions are settled in time order, each stretch in at most one per pass, then the
    stretches are judged again until none contradict (a pass costs O(n · reach)). Runs
    shorter than ``min_length`` are :func:`outlier_poses`' to judge."""
    dropped: set[int] = set()
    while True:
        judged = [i for i in judged_frames(states, anchors_only=False) if i not in dropped]
        if len(judged) < 2 * min_length:
            break
        losers = _contradictions(states, _Judge(states, judged, reach, max_steps, min_shift, max_turn_deg), reach, min_length)
        if not losers:
            break
        dropped.update(losers)
    return sorted(dropped)


def _contradictions(states: Sequence[FrameState], j: _Judge, reach: int, min_length: int) -> list[int]:
    """The frames :func:`conflicting_stretches` drops in one pass over ``j``'s stretches: each
    contradiction in time order whose stretches no earlier one of the pass involved."""
    judged = j.judged
    cuts = [k + 1 for k, linked in enumerate(j.link) if not linked]
    stretches = [range(a, b) for a, b in itertools.pairwise([0, *cuts, len(judged)])]
    evidence = [
        sum(states[judged[k]].num_inliers for k in s if states[judged[k]].status is LocalizationStatus.ANCHOR)
        for s in stretches
    ]

    def bridged(first: range, second: range) -> bool:
        """Stretches ``first`` before ``second`` agree across what lies between them."""
        return judged[second[0]] - judged[first[-1]] <= reach and j.agree(first[-1], second[0])

    out: list[int] = []
    settled = -2  # the last stretch a contradiction of this pass involved
    for a in range(len(stretches) - 1):
        first, second = stretches[a], stretches[a + 1]
        if a <= settled + 1:
            continue  # beside a contradiction settled in this pass: judged again in the next
        if judged[second[0]] - judged[first[-1]] > reach:
            continue  # too far apart to judge
        if min(len(first), len(second)) < min_length or not (j.smooth(first) and j.smooth(second)):
            continue
        across = a + 2 < len(stretches) and bridged(first, stretches[a + 2])
        if across:
            losers = [a + 1]
        elif a > 0 and bridged(stretches[a - 1], second):
            losers = [a]
        elif evidence[a] != evidence[a + 1]:
            losers = [a + 1] if evidence[a] > evidence[a + 1] else [a]
        else:
            losers = [a, a + 1]
        out.extend(judged[k] for s in losers for k in stretches[s])
        settled = a + 2 if across else a + 1
    return out
