"""Association of estimates to ground-truth frames by timestamp (evo's ``--t_max_diff``).

Every ground-truth frame is paired with the estimate nearest in time, if it lies within the
tolerance; an estimate is used for one ground-truth frame at most (the nearest one), so a single
estimate can never count as two localized frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from logproc.errors import EvalError

#: The bench scoring's tolerance: estimates carry the source image's stamp exactly.
DEFAULT_T_MAX_DIFF_NS = 1_000_000


@dataclass(frozen=True)
class Association:
    """``est_index[i]`` is the estimate of ground-truth frame ``i``, or -1 if it has none.

    ``est_index`` (N_gt,) intp; ``dt_ns`` (N_gt,) int64, estimate stamp (offset applied) minus
    the ground-truth stamp, 0 where unmatched.
    """

    est_index: NDArray[np.intp]
    dt_ns: NDArray[np.int64]

    @property
    def matched(self) -> NDArray[np.bool_]:
        return self.est_index >= 0

    @property
    def num_matched(self) -> int:
        return int(np.count_nonzero(self.matched))


def associate(
    gt_stamps_ns: NDArray[np.int64],
    est_stamps_ns: NDArray[np.int64],
    *,
    t_max_diff_ns: int = DEFAULT_T_MAX_DIFF_NS,
    t_offset_ns: int = 0,
) -> Association:
    """Pair ground-truth stamps (N_gt,) with estimate stamps (N_est,), both sorted.

    ``t_offset_ns`` is added to the estimate stamps first (as evo's ``--t_offset``). A pair is
    kept when ``|est + offset - gt| <= t_max_diff_ns``.
    """
    if t_max_diff_ns < 0:
        raise EvalError(f"the time tolerance must be >= 0, got {t_max_diff_ns} ns")
    gt = np.asarray(gt_stamps_ns, dtype=np.int64)
    est = np.asarray(est_stamps_ns, dtype=np.int64) + np.int64(t_offset_ns)
    est_index = np.full(len(gt), -1, dtype=np.intp)
    dt = np.zeros(len(gt), dtype=np.int64)
    if len(gt) == 0 or len(est) == 0:
        return Association(est_index, dt)
    # Nearest estimate of every GT stamp: the one at or just before, or just after.
    right = np.searchsorted(est, gt, side="left")
    left = np.clip(right - 1, 0, len(est) - 1)
    right = np.clip(right, 0, len(est) - 1)
    d_left = np.abs(est[left] - gt)
    d_right = np.abs(est[right] - gt)
    nearest = np.where(d_right < d_left, right, left)
    d_nearest = np.minimum(d_left, d_right)
    ok = d_nearest <= t_max_diff_ns
    # One GT frame per estimate: the closest GT frame keeps it (ties: the earlier one).
    taken: dict[int, int] = {}
    for i in np.flatnonzero(ok):
        j = int(nearest[i])
        if j in taken and d_nearest[taken[j]] <= d_nearest[i]:
            continue
        taken[j] = int(i)
    for j, g in taken.items():
        est_index[g] = j
        dt[g] = est[j] - gt[g]
    return Association(est_index, dt)
