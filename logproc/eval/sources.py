"""Where estimates and ground truth come from: pose files and recordings.

A thin layer over the readers of :mod:`logproc.io` (``open_recording(...).poses()``,
``read_results``, ``pose_files.read_tum``): it decides what an input is and which topic holds
the estimate.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from logproc.errors import EvalError, LogprocError, RecordingError
from logproc.eval.trajectory import Trajectory
from logproc.records import LocalizationResult, PoseSample

if TYPE_CHECKING:
    from logproc.io.extrinsics import Extrinsic

#: The output contract's topics.
CAMERA_POSE_TOPIC = "/logproc/camera_pose"
LOCALIZATION_TOPIC = "/logproc/localization"

#: Suffixes read as pose files; anything else is opened as a recording.
POSE_FILE_SUFFIXES = (".tum", ".txt")


@dataclass(frozen=True)
class Source:
    """Poses read from one input, with the per-frame results when it had them."""

    path: Path
    kind: str  # "tum" or "recording"
    trajectory: Trajectory
    results: list[LocalizationResult] | None
    topic: str | None
    warnings: tuple[str, ...] = ()  # what the reader said of the poses (e.g. a body's, not the camera's)

    def describe(self) -> dict[str, object]:
        return {
            "path": str(self.path),
            "kind": self.kind,
            "topic": self.topic,
            "poses": len(self.trajectory),
            "results": None if self.results is None else len(self.results),
        }


def is_pose_file(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() in POSE_FILE_SUFFIXES


def load_estimate(path: Path, *, topic: str = CAMERA_POSE_TOPIC) -> Source:
    """An estimate: a TUM file, or an output recording (``topic`` poses + its results)."""
    path = _existing(Path(path), "estimate")
    if is_pose_file(path):
        return Source(path, "tum", Trajectory.from_pose_samples(read_tum(path)), None, None)
    results = _read_results_or_none(path)
    try:
        samples, _ = read_recording_poses(path, topic)
    except RecordingError:
        if not results:
            raise
        # No pose topic: the results carry the same poses (see the output contract).
        return Source(path, "recording", Trajectory.from_results(results), results, LOCALIZATION_TOPIC)
    return Source(path, "recording", Trajectory.from_pose_samples(samples), results, topic)


def load_ground_truth(path: Path, *, topic: str | None = None, extrinsic: Extrinsic | None = None) -> Source:
    """Ground truth: a TUM file, or a pose topic of a recording (``topic``; None: the reader's
    pick), as the camera's ``world_from_cam``: a recording's poses of another frame go through
    ``extrinsic`` as map poses do (auto: its ``/tf_static``); a TUM file's only through an
    extrinsic file."""
    from logproc.io.extrinsics import Extrinsic

    path = _existing(Path(path), "ground truth")
    extrinsic = extrinsic or Extrinsic()
    warnings: tuple[str, ...] = ()
    tum = is_pose_file(path)
    if tum:
        if extrinsic.mode == "tf":
            raise EvalError(
                "--extrinsic tf:FRAME needs a recording's /tf_static, and the ground truth is a pose file",
                path=path, hint="pass --extrinsic FILE (body_from_cam)",
            )
        samples = read_tum(path)
        if extrinsic.body_from_cam is not None:
            body_from_cam = extrinsic.body_from_cam
            samples = [
                PoseSample(s.stamp_ns, s.log_time_ns, s.frame_id, s.child_frame_id, s.parent_from_child @ body_from_cam)
                for s in samples
            ]
    else:
        samples, warnings = read_recording_poses(path, topic, extrinsic)
    if not samples:
        raise EvalError("the ground truth has no poses", path=path, hint="check the GT file or --gt-topic")
    if tum:
        return Source(path, "tum", Trajectory.from_pose_samples(samples), None, None)
    return Source(path, "recording", Trajectory.from_pose_samples(samples), None, topic, warnings)


def _existing(path: Path, what: str) -> Path:
    if not path.exists():
        raise EvalError(f"{what} not found", path=path, hint="check the path")
    return path


def _read_results_or_none(path: Path) -> list[LocalizationResult] | None:
    try:
        results = read_results(path)
    except RecordingError:
        return None
    return results or None


# --- the readers (logproc.io) -------------------------------------------------------------


def read_tum(path: Path) -> list[PoseSample]:
    from logproc.io.pose_files import read_tum as io_read_tum

    return io_read_tum(path)


def read_recording_poses(
    path: Path, topic: str | None, extrinsic: Extrinsic | None = None
) -> tuple[list[PoseSample], tuple[str, ...]]:
    """The pose samples of ``topic`` (None: the reader's detected pose topic) as they are, or
    with an ``extrinsic`` the camera's (:meth:`Recording.camera_poses`); and the reader's
    warnings."""
    from logproc.io import open_recording
    from logproc.io.extrinsics import Extrinsic

    try:
        with open_recording(path, pose_topic=topic, extrinsic=extrinsic or Extrinsic()) as rec:
            samples = list(rec.poses() if extrinsic is None else rec.camera_poses())
            return samples, tuple(rec.report().warnings())
    except RecordingError:
        raise
    except LogprocError as err:
        raise RecordingError(err.message, path=path, hint=err.hint) from err


def read_results(path: Path) -> list[LocalizationResult]:
    from logproc.io import read_results as io_read_results

    return io_read_results(path)
