"""Motion checks against the localized neighbours in time: a pose registered from borrowed
links (temporal matching, refinement) must lie where its neighbours' motion puts it, else it
is taken for aliasing (repetitive ground gives a consistent but shifted registration)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from logproc.geometry import FloatArray
from logproc.stages.query import FrameState


def expected_position(index: int, states: Sequence[FrameState]) -> tuple[FloatArray, float] | None:
    """Camera centre (3,) predicted from the nearest localized frames on both sides (or one
    side, extrapolated), and the typical step length per frame around it."""
    loc = [i for i, s in enumerate(states) if s.localized and s.cam_from_world is not None]
    if len(loc) < 2:
        return None
    centres = {i: states[i].cam_from_world.inverse().translation for i in loc}  # type: ignore[union-attr]
    before = [i for i in loc if i < index]
    after = [i for i in loc if i > index]
    steps = [np.linalg.norm(centres[b] - centres[a]) / (b - a) for a, b in itertools.pairwise(loc)]
    step = float(np.median(steps)) if steps else 0.0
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
    """Frames between ``index`` and the nearest localized frame (len(states) when none is)."""
    best = len(states)
    for k, s in enumerate(states):
        if s.localized:
            best = min(best, abs(k - index))
    return best


def jumps_away(index: int, states: Sequence[FrameState], centre_xyz: FloatArray, max_steps: float) -> bool:
    """True when a camera centre (3,) for frame ``index`` lies more than ``max_steps`` typical
    steps (times the frames to the nearest localized one) from where the neighbours put it.
    False when there is no prediction (fewer than two localized frames)."""
    predicted = expected_position(index, states)
    if predicted is None:
        return False
    centre, step = predicted
    jump = float(np.linalg.norm(np.asarray(centre_xyz) - centre))
    return step > 0 and jump > max_steps * step * max(1, distance_to_localized(index, states))
