"""Rebuild a Rerun recording from result files (``logproc view``).

Inputs: the output MCAP (``/logproc/localization`` per frame, see the output contract, and the
keypoint / inlier / match channels when the run wrote them), and
optionally the map directory, a ground-truth pose file (TUM), the mission recording for IMU,
and a recording with the mission images (the mission recording, or the output MCAP when it
carries the input channels). Everything goes through the same :class:`RerunLogger` the
pipeline uses, so a live run and ``logproc view`` show the same entities.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from logproc.errors import LogprocError, MapError, RecordingError
from logproc.geometry import FloatArray, Pose
from logproc.io.pose_files import read_tum
from logproc.io.recording import open_recording
from logproc.io.results import FrameAnnotations, read_annotations
from logproc.io.results import read_results as read_result_messages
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
    annotated: int  # results with keypoints / inliers / matches in the output MCAP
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


def read_results(path: str | Path) -> list[LocalizationResult]:
    """The ``/logproc/localization`` results of an output MCAP, by frame index."""
    results = read_result_messages(path)
    if not results:
        raise RecordingError(
            "no /logproc/localization messages",
            path=path,
            hint="give the output MCAP of `logproc localize` or `logproc run`",
        )
    return sorted(results, key=lambda r: r.frame_index)


def read_ground_truth(path: str | Path) -> list[PoseSample]:
    """Ground-truth camera poses from a TUM file (world_from_cam)."""
    return read_tum(path)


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
    counts = dict(
        map_points=0, map_cameras=0, imu_samples=0, gt_poses=0, frames_with_image=0, annotated=0
    )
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
    notes = read_annotations(results_path)
    counts["annotated"] = sum(r.stamp_ns in notes for r in results)
    shown: set[int] = set()
    source = images_from or imu_from or results_path
    frames = _frames(source, explicit=images_from is not None)
    with Progress("view", total=len(results), quiet=quiet) as progress:
        for frame in frames:
            result = by_stamp.get(frame.stamp_ns)
            if result is None or result.frame_index in shown:
                continue
            shown.add(result.frame_index)
            note = notes.get(result.stamp_ns, FrameAnnotations())
            logger.log_frame(
                dataclasses.replace(frame, index=result.frame_index),
                result,
                keypoints_xy=note.keypoints_xy,
                inlier_keypoints_xy=note.inliers_xy,
                inlier_points_xyz=note.inlier_points_xyz,
            )
            counts["frames_with_image"] += 1
            progress.advance()
        for result in results:
            if result.frame_index not in shown:
                note = notes.get(result.stamp_ns, FrameAnnotations())
                logger.log_result(result, inlier_points_xyz=note.inlier_points_xyz)
                progress.advance()
    logger.log_trajectory(results)
    logger.log_stats(results)
    if imu_from is not None:
        for batch in _batched(_imu(imu_from), IMU_BATCH):
            logger.log_imu(batch)
            counts["imu_samples"] += len(batch)
    return ViewCounts(results=len(results), **counts)


def _open(path: str | Path) -> Any:
    return open_recording(path)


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
