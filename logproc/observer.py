"""What the pipelines tell a viewer. The drivers call it; ``logproc.viz.RerunLogger``
implements it; stages never see it."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from logproc.geometry import Pose
from logproc.records import Frame, ImuSample, LocalizationResult


class Observer(Protocol):
    def log_map(
        self,
        points_xyz: NDArray[np.float64],
        colors_rgb: NDArray[np.uint8],
        map_world_from_cam: Sequence[Pose],
        stamps_ns: Sequence[int],
    ) -> None: ...

    def log_frame(
        self,
        frame: Frame,
        result: LocalizationResult | None,
        *,
        keypoints_xy: NDArray[np.float64] | None = None,
        inlier_keypoints_xy: NDArray[np.float64] | None = None,
        enhanced: NDArray[np.uint8] | None = None,
        inlier_points_xyz: NDArray[np.float64] | None = None,
    ) -> None: ...

    def log_trajectory(self, results: Sequence[LocalizationResult]) -> None: ...

    def log_imu(self, samples: Sequence[ImuSample]) -> None: ...

    def log_stats(self, results: Sequence[LocalizationResult]) -> None: ...

    def close(self) -> None: ...
