"""Pose tracks over time: look up a pose at a frame's stamp (nearest or interpolated)."""

from __future__ import annotations

import bisect
from collections.abc import Iterable

from logproc.geometry import Pose
from logproc.records import PoseSample


class PoseTrack:
    """Time-sorted ``parent_from_child`` poses with lookup at arbitrary stamps (ns).

    A stamp within ``tolerance_ns`` of a sample takes that sample; a stamp between two samples
    at most ``max_gap_ns`` apart gets the geodesic interpolation; anything else gets None.
    Duplicate stamps keep the first sample.
    """

    def __init__(self, samples: Iterable[PoseSample]) -> None:
        ordered = sorted(samples, key=lambda s: s.stamp_ns)
        self.stamps_ns: list[int] = []
        self.poses: list[Pose] = []
        for s in ordered:
            if self.stamps_ns and s.stamp_ns == self.stamps_ns[-1]:
                continue
            self.stamps_ns.append(s.stamp_ns)
            self.poses.append(s.parent_from_child)

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def at(self, stamp_ns: int, *, tolerance_ns: int = 1_000_000, max_gap_ns: int = 200_000_000) -> Pose | None:
        if not self.stamps_ns:
            return None
        i = bisect.bisect_left(self.stamps_ns, stamp_ns)
        best = None
        for j in (i - 1, i):
            if 0 <= j < len(self.stamps_ns):
                d = abs(self.stamps_ns[j] - stamp_ns)
                if d <= tolerance_ns and (best is None or d < best[0]):
                    best = (d, j)
        if best is not None:
            return self.poses[best[1]]
        if 0 < i < len(self.stamps_ns):
            t0, t1 = self.stamps_ns[i - 1], self.stamps_ns[i]
            if t1 - t0 <= max_gap_ns:
                return self.poses[i - 1].interpolate(self.poses[i], (stamp_ns - t0) / (t1 - t0))
        return None
