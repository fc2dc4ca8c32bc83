"""The map: posed mapping frames -> local features, matches, 3-D points triangulated with
the poses held fixed, retrieval descriptors; saved in a map directory.

Map directory layout (read by localization and the viewer)::

    MAP_DIR/map.json         frames (name, stamps, image_id, world_from_cam), config, provenance
    MAP_DIR/reconstruction/  COLMAP binary model (cameras.bin, images.bin, points3D.bin); its
                             images are named ``<frame name>.jpg`` (``MapFrame.image_name``)
    MAP_DIR/images/          the frames' (enhanced) images, ``<image_name>`` (``keep_images``):
                             ``colmap gui --import_path reconstruction --image_path images``
    MAP_DIR/features.h5      local features, hloc layout, keyed by the model's image names
    MAP_DIR/points.npz       points_xyz (P, 3), points_rgb (P, 3), per-keypoint point index
    MAP_DIR/retrieval.npz    retrieval vocabulary + global descriptors of the map frames
    MAP_DIR/cache/           pair matches (reused on rebuild)
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from logproc.errors import LogprocError, MapError
from logproc.frontend.features import Features
from logproc.geometry import Camera, FloatArray, Pose

IntArray = NDArray[np.int64]

MAP_FORMAT_VERSION = 2


@dataclass(frozen=True)
class MapFrame:
    """A posed map frame. ``image_id`` is its id in the COLMAP reconstruction (1-based)."""

    image_id: int
    name: str
    stamp_ns: int
    log_time_ns: int
    world_from_cam: Pose
    camera: Camera

    @property
    def image_name(self) -> str:
        """The frame's name in the COLMAP model, in features.h5 and in ``images/`` (hloc's
        convention: one name for all three, with the image file's extension)."""
        return f"{self.name}.jpg"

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
    _triangulated: dict[int, tuple[Features, IntArray]] = field(default_factory=dict, repr=False, compare=False)

    def triangulated(self, i: int) -> tuple[Features, IntArray]:
        """Frame i's keypoints that have a 3-D point (the only ones a 2D-3D link can use) and
        their indices among the frame's keypoints (K_i,); computed once per frame."""
        if i not in self._triangulated:
            index = np.flatnonzero(self.point_index[i] >= 0).astype(np.int64)
            self._triangulated[i] = (self.features[i].subset(index), index)
        return self._triangulated[i]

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

    @staticmethod
    def from_json(data: Any, path: Path) -> MapStatistics:
        """From map.json's ``statistics``; MapError naming ``path`` when a field is missing or
        not a number."""
        try:
            types = {f.name: f.type for f in dataclasses.fields(MapStatistics)}
            values: dict[str, Any] = {k: (int if types[k] == "int" else float)(data[k]) for k in data if k in types}
            return MapStatistics(**values)
        except (KeyError, TypeError, ValueError) as err:
            raise MapError(f"map.json has unusable statistics ({err})", path=path, hint="rebuild the map") from err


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
    if not isinstance(data, dict) or not isinstance(data.get("frames", []), list):
        raise MapError("map.json is not a map description", path=path, hint="rebuild the map")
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
    try:
        frames = [MapFrame.from_json(f) for f in info.pop("frames")]
    except (KeyError, TypeError, ValueError, LogprocError) as err:
        raise MapError(
            f"map.json has an unusable frame entry ({type(err).__name__}: {err})",
            path=map_dir / "map.json", hint="rebuild the map with `logproc map REC -o DIR`",
        ) from err
    try:
        with np.load(map_dir / "points.npz") as data:
            xyz = np.asarray(data["points_xyz"], dtype=np.float64)
            rgb = np.asarray(data["points_rgb"], dtype=np.uint8)
            flat = np.asarray(data["point_index"], dtype=np.int64)
            offsets = np.asarray(data["offsets"], dtype=np.int64)
    except (OSError, KeyError, ValueError, EOFError) as err:
        raise MapError(
            f"cannot read points.npz ({type(err).__name__}: {err})", path=map_dir / "points.npz",
            hint="rebuild the map with `logproc map REC -o DIR --overwrite`",
        ) from err
    features = load_features(map_dir / "features.h5", [f.image_name for f in frames])
    point_index = [flat[offsets[i] : offsets[i + 1]] for i in range(len(frames))]
    for f, feats, idx in zip(frames, features, point_index, strict=True):
        if len(feats) != len(idx):
            raise MapError(f"features of frame {f.name} do not match points.npz", path=map_dir)
    return Map(map_dir, frames, features, point_index, xyz, rgb, info)


def open_map(map_dir: Path) -> Map:
    """Load the map in ``map_dir`` with its features (MapError when anything is missing)."""
    from logproc.frontend.feature_cache import FeatureCache

    def load_features(path: Path, names: Sequence[str]) -> list[Features]:
        with FeatureCache(path, None, mode="r") as cache:
            missing = [n for n in names if n not in cache]
            if missing:
                raise MapError(f"features of {len(missing)} map frames missing", path=path)
            return [cache.get(n) for n in names]

    return load_map(map_dir, load_features)
