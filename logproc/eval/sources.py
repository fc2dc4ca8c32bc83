"""Where estimates and ground truth come from: pose files and recordings.

A thin adapter over the readers of :mod:`logproc.io` (``open_recording(...).poses()``,
``read_results``, ``pose_files.read_tum``). Until those land, a small built-in fallback reads
TUM files and ROS 2 MCAP outputs (``# ADAPTER``: drop it once logproc.io has the readers).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from logproc.errors import EvalError, LogprocError, RecordingError
from logproc.eval.trajectory import Trajectory
from logproc.geometry import Pose, join_stamp, ns_from_sec
from logproc.records import LocalizationResult, LocalizationStatus, PoseSample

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
        samples = read_recording_poses(path, topic)
    except RecordingError:
        if not results:
            raise
        # No pose topic: the results carry the same poses (see the output contract).
        return Source(path, "recording", Trajectory.from_results(results), results, LOCALIZATION_TOPIC)
    return Source(path, "recording", Trajectory.from_pose_samples(samples), results, topic)


def load_ground_truth(path: Path, *, topic: str | None = None) -> Source:
    """Ground truth: a TUM file, or a pose topic of a recording (``topic``; None: the reader's pick)."""
    path = _existing(Path(path), "ground truth")
    if is_pose_file(path):
        return Source(path, "tum", Trajectory.from_pose_samples(read_tum(path)), None, None)
    samples = read_recording_poses(path, topic)
    return Source(path, "recording", Trajectory.from_pose_samples(samples), None, topic)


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


# --- the readers: logproc.io when present, else the fallback ----------------------------


def _io_attr(module: str, name: str) -> Callable[..., Any] | None:
    import importlib

    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError:
        return None
    attr = getattr(mod, name, None)
    return attr if callable(attr) else None


def read_tum(path: Path) -> list[PoseSample]:
    reader = _io_attr("logproc.io.pose_files", "read_tum")
    if reader is not None:
        return list(reader(path))
    return _fallback_read_tum(path)


def read_recording_poses(path: Path, topic: str | None) -> list[PoseSample]:
    opener = _io_attr("logproc.io", "open_recording")
    if opener is not None:
        try:
            recording = opener(path, pose_topic=topic)
            return list(recording.poses())
        except RecordingError:
            raise
        except LogprocError as err:
            raise RecordingError(err.message, path=path, hint=err.hint) from err
    return [s for s in _fallback_mcap(path, topic or CAMERA_POSE_TOPIC) if isinstance(s, PoseSample)]


def read_results(path: Path) -> list[LocalizationResult]:
    reader = _io_attr("logproc.io", "read_results")
    if reader is not None:
        return list(reader(path))
    return [r for r in _fallback_mcap(path, LOCALIZATION_TOPIC) if isinstance(r, LocalizationResult)]


# ADAPTER: the fallback readers below go once logproc.io provides read_tum / open_recording /
# read_results. They read what logproc itself writes: TUM text and ROS 2 MCAP outputs.


def _fallback_read_tum(path: Path) -> list[PoseSample]:
    samples = []
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise EvalError(f"cannot read the pose file: {err}", path=path) from err
    for lineno, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        try:
            if len(fields) != 8:
                raise ValueError(f"{len(fields)} fields")
            values = [float(v) for v in fields[1:]]
            if not all(math.isfinite(v) for v in values):
                raise ValueError("non-finite value")
            pose = Pose.from_quat_xyzw(values[3:7], values[0:3])
            stamp = ns_from_sec(fields[0])
        except (ValueError, LogprocError) as err:
            raise EvalError(
                f"line {lineno} is not a TUM pose ({err})",
                path=path,
                hint="each line: timestamp_s tx ty tz qx qy qz qw",
            ) from err
        samples.append(PoseSample(stamp, stamp, "map", "camera", pose))
    return samples


def _fallback_mcap(path: Path, topic: str) -> list[PoseSample | LocalizationResult]:
    if path.suffix.lower() != ".mcap" or not path.is_file():
        raise RecordingError(
            "only ROS 2 MCAP files can be read until logproc.io's readers are installed",
            path=path,
        )
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: list[PoseSample | LocalizationResult] = []
    found = False
    try:
        with path.open("rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
            if summary is not None:
                found = any(c.topic == topic for c in summary.channels.values())
            for _schema, _channel, message, msg in reader.iter_decoded_messages(topics=[topic]):
                found = True
                stamp = join_stamp(msg.header.stamp.sec, msg.header.stamp.nanosec)
                if topic == LOCALIZATION_TOPIC:
                    has_pose = bool(msg.has_pose)
                    pose = _pose_of(msg.pose) if has_pose else None
                    out.append(
                        LocalizationResult(
                            frame_index=int(msg.frame_index),
                            stamp_ns=stamp,
                            log_time_ns=int(message.log_time),
                            status=LocalizationStatus.from_code(int(msg.status)),
                            num_inliers=int(msg.num_inliers),
                            num_matches=int(msg.num_matches),
                            stage=str(msg.stage),
                            world_from_cam=pose,
                            camera_frame_id=str(msg.camera_frame_id),
                        )
                    )
                else:
                    out.append(
                        PoseSample(stamp, int(message.log_time), msg.header.frame_id, "camera",
                                   _pose_of(msg.pose))
                    )
    except (OSError, ValueError, KeyError, AttributeError) as err:
        raise RecordingError(f"cannot read topic {topic}: {err}", path=path) from err
    if not found:
        raise RecordingError(f"no topic {topic}", path=path, hint="name the pose topic to read")
    return out


def _pose_of(msg: Any) -> Pose:
    o, p = msg.orientation, msg.position
    return Pose.from_quat_xyzw((o.x, o.y, o.z, o.w), (p.x, p.y, p.z))
