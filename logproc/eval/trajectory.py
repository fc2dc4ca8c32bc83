"""Timed camera poses as plain arrays, the unit every metric works on.

A :class:`Trajectory` holds ``world_from_cam`` poses: ``stamps_ns`` (N,) int64,
``positions_xyz`` (N, 3) (camera centres in the world frame) and ``rotations`` (N, 3, 3)
(camera-to-world). Orientations as quaternions go through :mod:`logproc.geometry` only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from logproc.errors import EvalError
from logproc.geometry import FloatArray, Pose, quat_wxyz_from_xyzw, quat_xyzw_from_matrix
from logproc.records import LocalizationResult, PoseSample

IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Trajectory:
    """Poses ``world_from_cam`` at stamps, sorted by time.

    ``stamps_ns`` (N,) int64, ``positions_xyz`` (N, 3), ``rotations`` (N, 3, 3).
    """

    stamps_ns: IntArray
    positions_xyz: FloatArray
    rotations: FloatArray

    def __post_init__(self) -> None:
        stamps = np.asarray(self.stamps_ns, dtype=np.int64).reshape(-1)
        n = len(stamps)
        positions = np.asarray(self.positions_xyz, dtype=np.float64).reshape(n, 3)
        rotations = np.asarray(self.rotations, dtype=np.float64).reshape(n, 3, 3)
        if n > 1 and np.any(np.diff(stamps) < 0):
            raise EvalError("trajectory stamps are not sorted", hint="use Trajectory.from_poses")
        object.__setattr__(self, "stamps_ns", stamps)
        object.__setattr__(self, "positions_xyz", positions)
        object.__setattr__(self, "rotations", rotations)

    def __len__(self) -> int:
        return len(self.stamps_ns)

    @staticmethod
    def empty() -> Trajectory:
        return Trajectory(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3, 3)))

    @staticmethod
    def from_poses(stamps_ns: Sequence[int], world_from_cam: Sequence[Pose]) -> Trajectory:
        """From stamps (N,) and poses, sorted by stamp (stable: equal stamps keep their order)."""
        if len(stamps_ns) != len(world_from_cam):
            raise EvalError(f"{len(stamps_ns)} stamps but {len(world_from_cam)} poses")
        if not world_from_cam:
            return Trajectory.empty()
        stamps = np.asarray(stamps_ns, dtype=np.int64)
        order = np.argsort(stamps, kind="stable")
        positions = np.stack([p.translation for p in world_from_cam])
        rotations = np.stack([p.rotation for p in world_from_cam])
        return Trajectory(stamps[order], positions[order], rotations[order])

    @staticmethod
    def from_pose_samples(samples: Sequence[PoseSample]) -> Trajectory:
        """From pose samples (``parent_from_child`` = ``world_from_cam``), keyed by ``stamp_ns``."""
        return Trajectory.from_poses(
            [s.stamp_ns for s in samples], [s.parent_from_child for s in samples]
        )

    @staticmethod
    def from_results(results: Sequence[LocalizationResult]) -> Trajectory:
        """The localized results' poses (failed ones have none), keyed by ``stamp_ns``."""
        posed = [r for r in results if r.world_from_cam is not None]
        return Trajectory.from_poses(
            [r.stamp_ns for r in posed], [r.world_from_cam for r in posed if r.world_from_cam]
        )

    def subset(self, indices: NDArray[np.intp] | Sequence[int]) -> Trajectory:
        idx = np.asarray(indices, dtype=np.intp)
        return Trajectory(self.stamps_ns[idx], self.positions_xyz[idx], self.rotations[idx])

    def pose(self, i: int) -> Pose:
        return Pose(self.rotations[i], self.positions_xyz[i])

    @property
    def orientations_quat_wxyz(self) -> FloatArray:
        """(N, 4) unit quaternions (w, x, y, z), w >= 0."""
        if len(self) == 0:
            return np.zeros((0, 4))
        return np.stack([quat_wxyz_from_xyzw(quat_xyzw_from_matrix(r)) for r in self.rotations])

    def transformed(
        self, rotation: FloatArray, translation: FloatArray, scale: float = 1.0
    ) -> Trajectory:
        """Apply the similarity ``p' = scale * rotation @ p + translation`` to every pose.

        Rotations become ``rotation @ R_i``; scale acts on positions only (Sim(3) alignment).
        """
        rot = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
        trans = np.asarray(translation, dtype=np.float64).reshape(3)
        positions = scale * self.positions_xyz @ rot.T + trans
        rotations = np.einsum("ij,njk->nik", rot, self.rotations)
        return Trajectory(self.stamps_ns.copy(), positions, rotations)

    def inverted(self) -> Trajectory:
        """Every pose inverted (``world_from_cam`` <-> ``cam_from_world``), for diagnostics."""
        rot_t = np.transpose(self.rotations, (0, 2, 1))
        positions = -np.einsum("nij,nj->ni", rot_t, self.positions_xyz)
        return Trajectory(self.stamps_ns.copy(), positions, rot_t)
