"""Rebuild a Rerun recording from result files (``logproc view``).

Inputs: the output MCAP (``/logproc/localization`` per frame, see the output contract), and
optionally the map directory, a ground-truth pose file (TUM), the mission recording for IMU,
and a recording with the mission images (the mission recording, or the output MCAP when it
carries the input channels). Everything goes through the same :class:`RerunLogger` the
pipeline uses, so a live run and ``logproc view`` show the same entities.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from logproc.errors import LogprocError, MapError, RecordingError, VizError
from logproc.geometry import FloatArray, Pose
from logproc.progress import Progress
from logproc.records import Frame, ImuSample, LocalizationResult, PoseSample
from logproc.viz.log import RerunLogger

#: IMU samples sent to Rerun per ``send_columns`` call: bounds memory on long missions.
IMU_BATCH = 20_000


@dataclass(frozen=True)
class MapContent:
    """What the viewer shows of a map: points (P, 3) + colours (P, 3) and the camera path."""

    points_xyz: FloatArray
    colors_rgb: NDArray[np.uint8]
    world_from_cams: list[Pose]
    stamps_ns: list[int]


@dataclass(frozen=True)
class ViewCounts:
    """What was logged, for the command's summary line."""

    results: int
    frames_with_image: int
    map_points: int
    map_cameras: int
    imu_samples: int
    gt_poses: int


def _pose_from_json(data: dict[str, Any]) -> Pose:
    quat = data["quat_xyzw"]
    translation = data.get("translation_xyz", data.get("t", data.get("translation")))
    if translation is None:
        raise KeyError("translation_xyz")
    return Pose.from_quat_xyzw(quat, translation)


def load_map(map_dir: str | Path) -> MapContent:
    """Map points (from ``reconstruction/`` via pycolmap, else ``points.npz``) and the map
    cameras (``map.json`` frames, else the reconstruction's images)."""
    root = Path(map_dir)
    if not root.is_dir():
        raise MapError("map directory does not exist", path=root, hint="give the MAP_DIR of `logproc map`")
    points = np.zeros((0, 3))
    colors = np.zeros((0, 3), dtype=np.uint8)
    poses: list[Pose] = []
    stamps: list[int] = []
    rec_dir = root / "reconstruction"
    reconstruction: Any = None
    if (rec_dir / "points3D.bin").is_file() or (rec_dir / "points3D.txt").is_file():
        import pycolmap

        try:
            reconstruction = pycolmap.Reconstruction(str(rec_dir))
        except Exception as err:  # pycolmap raises plain RuntimeError/ValueError
            raise MapError(f"cannot read the COLMAP model: {err}", path=rec_dir) from err
        items = list(reconstruction.points3D.values())
        if items:
            points = np.stack([np.asarray(p.xyz, dtype=np.float64) for p in items])
            colors = np.stack([np.asarray(p.color, dtype=np.uint8) for p in items])
    elif (root / "points.npz").is_file():
        with np.load(root / "points.npz") as data:
            points = np.asarray(data["points_xyz"], dtype=np.float64).reshape(-1, 3)
            if "points_rgb" in data:
                colors = np.asarray(data["points_rgb"], dtype=np.uint8).reshape(-1, 3)
            else:
                colors = np.full((len(points), 3), 200, dtype=np.uint8)
    map_json = root / "map.json"
    if map_json.is_file():
        try:
            info = json.loads(map_json.read_text())
            for frame in info.get("frames", []):
                poses.append(_pose_from_json(frame["world_from_cam"]))
                stamps.append(int(frame["stamp_ns"]))
        except (ValueError, KeyError, TypeError, LogprocError) as err:
            raise MapError(
                f"invalid map.json: {err!r}", path=map_json, hint="rebuild the map with `logproc map`"
            ) from err
    elif reconstruction is not None:
        images = sorted(reconstruction.images.values(), key=lambda im: im.name)
        for image in images:
            if image.has_pose:
                poses.append(Pose.from_pycolmap(image.cam_from_world()).inverse())
                stamps.append(len(stamps))  # no stamps without map.json: name order
    if not len(points) and not poses:
        raise MapError(
            "the map directory holds neither a reconstruction nor map.json",
            path=root,
            hint="give the MAP_DIR written by `logproc map`",
        )
    return MapContent(points, colors, poses, stamps)


def _io() -> Any:
    try:
        import logproc.io as io
    except ImportError as err:  # pragma: no cover - io is part of logproc
        raise VizError(f"the recording readers cannot be imported: {err}") from err
    return io


def read_results(path: str | Path) -> list[LocalizationResult]:
    """The ``/logproc/localization`` results of an output MCAP, by frame index."""
    reader = getattr(_io(), "read_results", None)
    if reader is None:
        try:
            reader = importlib.import_module("logproc.io.results").read_results
        except (ImportError, AttributeError):
            reader = None
    results = list(reader(path)) if reader is not None else _adapter_read_results(Path(path))
    if not results:
        raise RecordingError(
            "no /logproc/localization messages",
            path=path,
            hint="give the output MCAP of `logproc localize` or `logproc run`",
        )
    return sorted(results, key=lambda r: r.frame_index)


# ADAPTER (viz): reads /logproc/localization from a ROS 2 MCAP with mcap-ros2's decoder until
# logproc.io.read_results lands; delete it then (read_results above prefers logproc.io's).
def _adapter_read_results(path: Path) -> list[LocalizationResult]:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from logproc.geometry import join_stamp
    from logproc.records import LocalizationStatus

    out: list[LocalizationResult] = []
    try:
        with path.open("rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, _, message, msg in reader.iter_decoded_messages(topics=["/logproc/localization"]):
                pose = None
                if msg.has_pose:
                    p, q = msg.pose.position, msg.pose.orientation
                    pose = Pose.from_quat_xyzw([q.x, q.y, q.z, q.w], [p.x, p.y, p.z])
                status = LocalizationStatus.from_code(int(msg.status))
                out.append(
                    LocalizationResult(
                        frame_index=int(msg.frame_index),
                        stamp_ns=join_stamp(msg.header.stamp.sec, msg.header.stamp.nanosec),
                        log_time_ns=int(message.log_time),
                        status=status,
                        num_inliers=int(msg.num_inliers),
                        num_matches=int(msg.num_matches),
                        stage=str(msg.stage),
                        world_from_cam=pose if status is not LocalizationStatus.FAILED else None,
                        camera_frame_id=str(msg.camera_frame_id),
                    )
                )
    except (OSError, McapError, ValueError, KeyError, AttributeError) as err:
        raise RecordingError(
            f"cannot read the localization results: {err}",
            path=path,
            hint="give the output MCAP of `logproc localize` or `logproc run`",
        ) from err
    return out


def read_ground_truth(path: str | Path) -> list[PoseSample]:
    """Ground-truth camera poses from a TUM file (world_from_cam)."""
    pose_files = getattr(_io(), "pose_files", None)
    if pose_files is None:
        try:
            pose_files = importlib.import_module("logproc.io.pose_files")
        except ImportError:
            return _adapter_read_tum(Path(path))
    return _as_pose_samples(pose_files.read_tum(path))


# ADAPTER (viz): TUM lines ``t tx ty tz qx qy qz qw`` (world_from_cam) until
# logproc.io.pose_files lands; delete it then.
def _adapter_read_tum(path: Path) -> list[PoseSample]:
    from logproc.geometry import ns_from_sec

    out: list[PoseSample] = []
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise RecordingError(f"cannot read the pose file: {err}", path=path) from err
    for number, line in enumerate(lines, start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        try:
            if len(fields) != 8:
                raise ValueError(f"{len(fields)} fields instead of 8")
            values = [float(v) for v in fields[1:]]
            stamp = ns_from_sec(fields[0])
            pose = Pose.from_quat_xyzw(values[3:7], values[:3])
        except (ValueError, LogprocError) as err:
            raise RecordingError(
                f"line {number} is not a TUM pose ({err})",
                path=path,
                hint="each line: timestamp_s tx ty tz qx qy qz qw",
            ) from err
        out.append(PoseSample(stamp, stamp, "map", "camera", pose))
    return out


def _as_pose_samples(track: Any) -> list[PoseSample]:
    """``read_tum``'s result as PoseSamples: a list of them, or an object with ``samples``,
    or with ``stamps_ns`` + ``poses``."""
    if isinstance(track, list | tuple):
        return list(track)
    if hasattr(track, "samples"):
        return list(track.samples)
    stamps = list(track.stamps_ns)
    poses = list(track.poses)
    return [PoseSample(int(t), int(t), "map", "camera", p) for t, p in zip(stamps, poses, strict=True)]


def _batched(items: Iterable[ImuSample], size: int) -> Iterator[list[ImuSample]]:
    batch: list[ImuSample] = []
    for item in items:
        batch.append(item)
        if len(batch) >= size:
            yield batch
            batch = []
    if batch:
        yield batch


def build_recording(
    logger: RerunLogger,
    results_path: str | Path,
    *,
    map_dir: str | Path | None = None,
    gt_path: str | Path | None = None,
    imu_from: str | Path | None = None,
    images_from: str | Path | None = None,
    quiet: bool = False,
) -> ViewCounts:
    """Log everything the result files hold to ``logger`` (which the caller closes).

    Mission images come from ``images_from``, else ``imu_from``, else the output MCAP itself
    (when it carries the input image channel); frames are matched to results by
    ``header.stamp``, and shown on the result's frame index. Frames without a result were not
    processed (decimated by the run) and are skipped; results without an image still move
    the camera.
    """
    results = read_results(results_path)
    counts = dict(map_points=0, map_cameras=0, imu_samples=0, gt_poses=0, frames_with_image=0)
    if map_dir is not None:
        content = load_map(map_dir)
        logger.log_map(content.points_xyz, content.colors_rgb, content.world_from_cams, content.stamps_ns)
        counts["map_points"] = len(content.points_xyz)
        counts["map_cameras"] = len(content.world_from_cams)
    if gt_path is not None:
        gt = read_ground_truth(gt_path)
        logger.log_ground_truth(gt)
        counts["gt_poses"] = len(gt)

    by_stamp = {r.stamp_ns: r for r in results}
    shown: set[int] = set()
    source = images_from or imu_from or results_path
    frames = _frames(source, explicit=images_from is not None)
    with Progress("view", total=len(results), quiet=quiet) as progress:
        for frame in frames:
            result = by_stamp.get(frame.stamp_ns)
            if result is None or result.frame_index in shown:
                continue
            shown.add(result.frame_index)
            logger.log_frame(dataclasses.replace(frame, index=result.frame_index), result)
            counts["frames_with_image"] += 1
            progress.advance()
        for result in results:
            if result.frame_index not in shown:
                logger.log_result(result)
                progress.advance()
    logger.log_trajectory(results)
    logger.log_stats(results)
    if imu_from is not None:
        for batch in _batched(_imu(imu_from), IMU_BATCH):
            logger.log_imu(batch)
            counts["imu_samples"] += len(batch)
    return ViewCounts(results=len(results), **counts)


def _open(path: str | Path) -> Any:
    opener = getattr(_io(), "open_recording", None)
    if opener is None:
        raise VizError("this logproc has no recording reader (logproc.io.open_recording)", path=path)
    return opener(path)


def _frames(path: str | Path, *, explicit: bool) -> Iterator[Frame]:
    """The recording's camera frames; none when it has no images and was not asked for them
    (an error after the first frame is always raised)."""
    recording = _open(path)
    yielded = 0
    try:
        for frame in recording.frames():
            yielded += 1
            yield frame
    except RecordingError:
        if explicit or yielded:
            raise


def _imu(path: str | Path) -> Iterator[ImuSample]:
    recording = _open(path)
    yield from recording.imu()


__all__: Sequence[str] = ("MapContent", "ViewCounts", "build_recording", "load_map", "read_results")
