"""The map: posed mapping frames -> local features, matches, 3-D points triangulated with
the poses held fixed, retrieval descriptors; saved in a map directory.

Map directory layout (read by localization and the viewer)::

    MAP_DIR/map.json         frames (name, stamps, image_id, world_from_cam), config, provenance
    MAP_DIR/reconstruction/  COLMAP binary model (cameras.bin, images.bin, points3D.bin)
    MAP_DIR/features.h5      local features, hloc layout, keyed by frame name
    MAP_DIR/points.npz       points_xyz (P, 3), points_rgb (P, 3), per-keypoint point index
    MAP_DIR/retrieval.npz    retrieval vocabulary + global descriptors of the map frames
    MAP_DIR/cache/           pair matches (reused on rebuild)
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from logproc.errors import MapError
from logproc.geometry import Camera, FloatArray, Pose, colmap_from_opencv_pixels
from logproc.stages.features import Features
from logproc.stages.triangulation import (
    Triangulated,
    build_tracks,
    fundamental_from_poses,
    sampson_error_px,
    triangulate_tracks,
)

IntArray = NDArray[np.int64]

MAP_FORMAT_VERSION = 1


@dataclass(frozen=True)
class MapFrame:
    """A posed map frame. ``image_id`` is its id in the COLMAP reconstruction (1-based)."""

    image_id: int
    name: str
    stamp_ns: int
    log_time_ns: int
    world_from_cam: Pose
    camera: Camera

    def to_json(self) -> dict[str, Any]:
        return {
            "image_id": self.image_id,
            "name": self.name,
            "stamp_ns": self.stamp_ns,
            "log_time_ns": self.log_time_ns,
            "world_from_cam": {
                "quat_xyzw": self.world_from_cam.quat_xyzw.tolist(),
                "translation_xyz": self.world_from_cam.translation.tolist(),
            },
            "camera": camera_to_json(self.camera),
        }

    @staticmethod
    def from_json(data: dict[str, Any]) -> MapFrame:
        pose = data["world_from_cam"]
        return MapFrame(
            image_id=int(data["image_id"]),
            name=str(data["name"]),
            stamp_ns=int(data["stamp_ns"]),
            log_time_ns=int(data["log_time_ns"]),
            world_from_cam=Pose.from_quat_xyzw(pose["quat_xyzw"], pose["translation_xyz"]),
            camera=camera_from_json(data["camera"]),
        )


def camera_to_json(camera: Camera) -> dict[str, Any]:
    return {
        "width": camera.width,
        "height": camera.height,
        "fx": camera.fx,
        "fy": camera.fy,
        "cx": camera.cx,
        "cy": camera.cy,
        "distortion_model": camera.distortion_model,
        "distortion": list(camera.distortion),
    }


def camera_from_json(data: dict[str, Any]) -> Camera:
    return Camera(
        width=int(data["width"]),
        height=int(data["height"]),
        fx=float(data["fx"]),
        fy=float(data["fy"]),
        cx=float(data["cx"]),
        cy=float(data["cy"]),
        distortion_model=str(data["distortion_model"]),
        distortion=tuple(float(d) for d in data["distortion"]),
    )


@dataclass
class Map:
    """A loaded map. ``point_index[i]`` (N_i,) gives, for each keypoint of frame i, the index
    of its 3-D point in ``points_xyz`` (P, 3), or -1."""

    directory: Path
    frames: list[MapFrame]
    features: list[Features]
    point_index: list[IntArray]
    points_xyz: FloatArray
    points_rgb: NDArray[np.uint8]
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def config(self) -> dict[str, Any]:
        return dict(self.info.get("config", {}))

    @property
    def centres_xyz(self) -> FloatArray:
        return np.stack([f.world_from_cam.translation for f in self.frames])


@dataclass(frozen=True)
class MapStatistics:
    """What ``logproc map-info`` prints."""

    num_frames: int
    num_points: int
    num_observations: int
    mean_track_length: float
    mean_reprojection_error_px: float
    median_reprojection_error_px: float
    frames_with_points: int
    mean_points_per_frame: float
    num_pairs: int = 0
    num_verified_matches: int = 0

    def to_json(self) -> dict[str, Any]:
        return dict(self.__dict__)


# --- pairs -----------------------------------------------------------------------------------


def temporal_pairs(num_frames: int, neighbours: int) -> set[tuple[int, int]]:
    """Each frame with its ``neighbours`` nearest frames in time order (half before, half after)."""
    half = max(1, neighbours // 2)
    return {(i, j) for i in range(num_frames) for j in range(i + 1, min(num_frames, i + half + 1))}


def covisible_pairs(
    frames: Sequence[MapFrame],
    similarity: FloatArray,
    per_frame: int,
    exclude: set[tuple[int, int]],
    max_view_angle_deg: float = 60.0,
) -> set[tuple[int, int]]:
    """Revisits: for each frame, the most similar frames by global descriptor (``similarity``
    (N, N)) whose viewing directions differ by less than ``max_view_angle_deg``."""
    if per_frame <= 0 or len(frames) < 2:
        return set()
    axes = np.stack([f.world_from_cam.rotation[:, 2] for f in frames])
    cos_view = axes @ axes.T
    sim = np.where(cos_view >= np.cos(np.radians(max_view_angle_deg)), similarity, -np.inf)
    np.fill_diagonal(sim, -np.inf)
    out: set[tuple[int, int]] = set()
    for i in range(len(frames)):
        order = np.argsort(-sim[i])
        taken = 0
        for j in order:
            if not np.isfinite(sim[i, j]) or taken >= per_frame:
                break
            pair = (min(i, int(j)), max(i, int(j)))
            if pair not in exclude:
                out.add(pair)
                taken += 1
    return out


def verify_with_poses(
    matches: IntArray,
    feats_i: Features,
    feats_j: Features,
    frame_i: MapFrame,
    frame_j: MapFrame,
    max_error_px: float,
) -> IntArray:
    """Keep the matches (M, 2) whose epipolar (Sampson) error under the known poses is small."""
    if not len(matches):
        return matches
    F = fundamental_from_poses(frame_i.camera, frame_i.world_from_cam, frame_j.camera, frame_j.world_from_cam)
    xy_i = frame_i.camera.undistort_points(feats_i.keypoints[matches[:, 0]].astype(np.float64))
    xy_j = frame_j.camera.undistort_points(feats_j.keypoints[matches[:, 1]].astype(np.float64))
    keep = sampson_error_px(F, xy_i, xy_j) <= max_error_px
    return matches[keep]


# --- the reconstruction ------------------------------------------------------------------------


def to_reconstruction(
    frames: Sequence[MapFrame],
    features: Sequence[Features],
    tri: Triangulated,
    colors: NDArray[np.uint8],
) -> Any:
    """A ``pycolmap.Reconstruction`` of the map (one camera per distinct intrinsics)."""
    import pycolmap

    rec = pycolmap.Reconstruction()
    camera_ids: dict[Camera, int] = {}
    for frame in frames:
        if frame.camera not in camera_ids:
            camera_ids[frame.camera] = len(camera_ids) + 1
            rec.add_camera_with_trivial_rig(frame.camera.to_pycolmap(camera_ids[frame.camera]))
    for frame, feats in zip(frames, features, strict=True):
        image = pycolmap.Image(
            name=frame.name,
            keypoints=colmap_from_opencv_pixels(feats.keypoints.astype(np.float64)),
            camera_id=camera_ids[frame.camera],
            image_id=frame.image_id,
        )
        rec.add_image_with_trivial_frame(image, frame.world_from_cam.inverse().to_pycolmap())
    order = np.argsort(tri.tracks.track, kind="stable")
    track_sorted = tri.tracks.track[order]
    starts = np.searchsorted(track_sorted, np.arange(len(tri.points_xyz) + 1))
    for t in range(len(tri.points_xyz)):
        obs = order[starts[t] : starts[t + 1]]
        track = pycolmap.Track()
        for o in obs:
            track.add_element(frames[int(tri.tracks.image[o])].image_id, int(tri.tracks.keypoint[o]))
        rec.add_point3D(tri.points_xyz[t], track, colors[t])
    return rec


def bundle_adjust_points(rec: Any) -> None:
    """Refine the 3-D points only: poses and intrinsics held constant."""
    import pycolmap

    from logproc.stages.bundle import solve_bundle

    config = pycolmap.BundleAdjustmentConfig()
    for image_id in rec.reg_image_ids():
        config.add_image(image_id)
        config.set_constant_rig_from_world_pose(rec.image(image_id).frame_id)
    solve_bundle(rec, config, refine_poses=False)


def point_index_from_reconstruction(
    rec: Any, frames: Sequence[MapFrame], features: Sequence[Features]
) -> tuple[list[IntArray], FloatArray, NDArray[np.uint8]]:
    """Per-keypoint point indices (dense 0..P-1) and the point arrays, from a reconstruction."""
    ids = sorted(rec.point3D_ids())
    dense = {pid: k for k, pid in enumerate(ids)}
    xyz = np.array([rec.point3D(pid).xyz for pid in ids]).reshape(-1, 3)
    rgb = np.array([rec.point3D(pid).color for pid in ids], dtype=np.uint8).reshape(-1, 3)
    index = []
    for frame, feats in zip(frames, features, strict=True):
        idx = np.full(len(feats), -1, np.int64)
        image = rec.image(frame.image_id)
        for k in image.get_observation_point2D_idxs():
            idx[k] = dense[image.point2D(k).point3D_id]
        index.append(idx)
    return index, xyz, rgb


def statistics(rec: Any, num_pairs: int = 0, num_verified: int = 0) -> MapStatistics:
    errors = np.array([rec.point3D(pid).error for pid in rec.point3D_ids()])
    per_frame = [rec.image(i).num_points3D for i in rec.reg_image_ids()]
    return MapStatistics(
        num_frames=rec.num_reg_images(),
        num_points=rec.num_points3D(),
        num_observations=int(rec.compute_num_observations()),
        mean_track_length=float(rec.compute_mean_track_length()) if rec.num_points3D() else 0.0,
        mean_reprojection_error_px=float(rec.compute_mean_reprojection_error()) if rec.num_points3D() else 0.0,
        median_reprojection_error_px=float(np.median(errors)) if len(errors) else 0.0,
        frames_with_points=int(sum(1 for n in per_frame if n > 0)),
        mean_points_per_frame=float(np.mean(per_frame)) if per_frame else 0.0,
        num_pairs=num_pairs,
        num_verified_matches=num_verified,
    )


def sample_colors(image: NDArray[np.uint8], keypoints: NDArray[np.float32]) -> NDArray[np.uint8]:
    """RGB (N, 3) at the nearest pixel of each keypoint (N, 2)."""
    h, w = image.shape[:2]
    x = np.clip(np.rint(keypoints[:, 0]).astype(int), 0, w - 1)
    y = np.clip(np.rint(keypoints[:, 1]).astype(int), 0, h - 1)
    px = image[y, x]
    if px.ndim == 1:
        px = np.repeat(px[:, None], 3, axis=1)
    return np.asarray(px, dtype=np.uint8)


def track_colors(tri: Triangulated, keypoint_colors: Sequence[NDArray[np.uint8]]) -> NDArray[np.uint8]:
    """Mean colour (T, 3) of each track's observations."""
    num = len(tri.points_xyz)
    acc = np.zeros((num, 3))
    cnt = np.zeros(num)
    for o in range(len(tri.tracks.track)):
        t = tri.tracks.track[o]
        acc[t] += keypoint_colors[int(tri.tracks.image[o])][int(tri.tracks.keypoint[o])]
        cnt[t] += 1
    return np.asarray(np.clip(acc / np.maximum(cnt, 1)[:, None], 0, 255), dtype=np.uint8)


def triangulate_map(
    frames: Sequence[MapFrame],
    features: Sequence[Features],
    pairs: Sequence[tuple[int, int]],
    matches: Sequence[IntArray],
    *,
    max_reprojection_error_px: float,
    min_triangulation_angle_deg: float,
    min_track_length: int,
) -> Triangulated:
    tracks = build_tracks([len(f) for f in features], pairs, matches)
    return triangulate_tracks(
        tracks,
        [f.keypoints.astype(np.float64) for f in features],
        [f.camera for f in frames],
        [f.world_from_cam for f in frames],
        max_reprojection_error_px=max_reprojection_error_px,
        min_triangulation_angle_deg=min_triangulation_angle_deg,
        min_track_length=min_track_length,
    )


def save_map(
    map_dir: Path,
    frames: Sequence[MapFrame],
    rec: Any,
    point_index: Sequence[IntArray],
    points_xyz: FloatArray,
    points_rgb: NDArray[np.uint8],
    info: dict[str, Any],
) -> None:
    """Write reconstruction/, points.npz and map.json (last: its presence marks a finished map)."""
    rec_dir = map_dir / "reconstruction"
    tmp_dir = map_dir / "reconstruction.tmp"
    if tmp_dir.exists():
        shutil.rmtree(tmp_dir)
    tmp_dir.mkdir(parents=True)
    rec.write_binary(str(tmp_dir))
    if rec_dir.exists():
        shutil.rmtree(rec_dir)
    tmp_dir.rename(rec_dir)
    offsets = np.concatenate([[0], np.cumsum([len(p) for p in point_index])]).astype(np.int64)
    _atomic_npz(
        map_dir / "points.npz",
        points_xyz=points_xyz,
        points_rgb=points_rgb,
        point_index=np.concatenate(point_index) if point_index else np.zeros(0, np.int64),
        offsets=offsets,
    )
    data = {"format_version": MAP_FORMAT_VERSION, **info, "frames": [f.to_json() for f in frames]}
    tmp = map_dir / "map.json.tmp"
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True))
    tmp.replace(map_dir / "map.json")


def _atomic_npz(path: Path, **arrays: Any) -> None:
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)


def read_map_json(map_dir: Path) -> dict[str, Any]:
    path = map_dir / "map.json"
    if not path.is_file():
        raise MapError(
            "not a map directory (no map.json)", path=map_dir, hint="build one with `logproc map REC -o DIR`"
        )
    try:
        data: dict[str, Any] = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise MapError(f"cannot read map.json: {err}", path=path) from err
    if data.get("format_version") != MAP_FORMAT_VERSION:
        raise MapError(
            f"map format {data.get('format_version')} is not {MAP_FORMAT_VERSION}",
            path=path,
            hint="rebuild the map with this logproc version",
        )
    return data


def load_map(map_dir: Path, load_features: Callable[[Path, Sequence[str]], list[Features]]) -> Map:
    """Load a map; ``load_features(path, names)`` reads the features file."""
    map_dir = Path(map_dir)
    info = read_map_json(map_dir)
    frames = [MapFrame.from_json(f) for f in info.pop("frames")]
    try:
        with np.load(map_dir / "points.npz") as data:
            xyz = np.asarray(data["points_xyz"], dtype=np.float64)
            rgb = np.asarray(data["points_rgb"], dtype=np.uint8)
            flat = np.asarray(data["point_index"], dtype=np.int64)
            offsets = np.asarray(data["offsets"], dtype=np.int64)
    except (OSError, KeyError, ValueError) as err:
        raise MapError(f"cannot read points.npz: {err}", path=map_dir / "points.npz") from err
    features = load_features(map_dir / "features.h5", [f.name for f in frames])
    point_index = [flat[offsets[i] : offsets[i + 1]] for i in range(len(frames))]
    for f, feats, idx in zip(frames, features, point_index, strict=True):
        if len(feats) != len(idx):
            raise MapError(f"features of frame {f.name} do not match points.npz", path=map_dir)
    return Map(map_dir, frames, features, point_index, xyz, rgb, info)


class FrameNamer:
    """Frame names from stamps (``"<stamp_ns>"``); a repeated stamp gets a ``-k`` suffix."""

    def __init__(self) -> None:
        self._seen: dict[int, int] = {}

    def __call__(self, stamp_ns: int) -> str:
        k = self._seen.get(stamp_ns, 0)
        self._seen[stamp_ns] = k + 1
        return f"{stamp_ns}" if k == 0 else f"{stamp_ns}-{k}"
