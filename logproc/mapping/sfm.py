"""Camera poses from the images alone: incremental SfM (pycolmap) on our own features.

For mapping recordings without poses (``logproc map --sfm``). The frames' features and pair
matches go into a COLMAP database, pycolmap verifies the pairs (two-view geometry) and runs
its incremental mapper; the largest model gives the poses. Scale and world frame are what SfM
makes of them (the first pair's camera frame, the scale of its baseline): say so to users.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from logproc.errors import MapError
from logproc.frontend.features import Features
from logproc.frontend.matching import Matcher
from logproc.geometry import Camera, Pose, colmap_from_opencv_pixels


@dataclass(frozen=True)
class SfmResult:
    """``world_from_cam[i]``: frame ``i``'s pose in the SfM frame, None when not registered."""

    world_from_cam: list[Pose | None]
    num_points: int
    num_models: int

    @property
    def num_registered(self) -> int:
        return sum(p is not None for p in self.world_from_cam)


def sequential_pairs(num_frames: int, neighbours: int, similarity: NDArray[np.float64] | None, per_frame: int) -> list[tuple[int, int]]:
    """Time neighbours (``neighbours`` // 2 after each frame) plus each frame's ``per_frame``
    most similar frames by global descriptor (revisits), as sorted ``(i, j)``, ``i < j``."""
    half = max(1, neighbours // 2)
    pairs = {(i, j) for i in range(num_frames) for j in range(i + 1, min(num_frames, i + half + 1))}
    if similarity is not None and per_frame > 0:
        for i in range(num_frames):
            order = np.argsort(-similarity[i])
            picked = 0
            for j in (int(k) for k in order):
                if picked >= per_frame:
                    break
                if abs(j - i) <= half:
                    continue
                pairs.add((min(i, j), max(i, j)))
                picked += 1
    return sorted(pairs)


def sfm_poses(
    names: Sequence[str],
    cameras: Sequence[Camera],
    features: Sequence[Features],
    pairs: Sequence[tuple[int, int]],
    matcher: Matcher,
    *,
    seed: int = 0,
    work_dir: Path | None = None,
) -> SfmResult:
    """Incremental SfM of frames ``names`` (their ``cameras``' intrinsics kept fixed).

    ``features[i]``: keypoints in OpenCV pixels; ``pairs``: ``(i, j)`` frame indices to match.
    """
    import pycolmap

    if len(names) < 2:
        raise MapError(f"SfM needs at least 2 frames, got {len(names)}")
    with tempfile.TemporaryDirectory(prefix="logproc-sfm-", dir=work_dir) as tmp:
        root = Path(tmp)
        database = root / "database.db"
        db = pycolmap.Database.open(str(database))
        try:
            camera_ids: dict[Camera, int] = {}
            image_ids: list[int] = []
            for name, camera, feats in zip(names, cameras, features, strict=True):
                if camera not in camera_ids:
                    camera_ids[camera] = int(db.write_camera(camera.to_pycolmap(len(camera_ids) + 1), use_camera_id=True))
                    rig = pycolmap.Rig(rig_id=camera_ids[camera])
                    rig.add_ref_sensor(pycolmap.sensor_t(pycolmap.SensorType.CAMERA, camera_ids[camera]))
                    db.write_rig(rig, use_rig_id=True)
                image = pycolmap.Image(name=name, camera_id=camera_ids[camera], image_id=len(image_ids) + 1)
                image_id = int(db.write_image(image, use_image_id=True))
                frame = pycolmap.Frame(frame_id=image_id, rig_id=camera_ids[camera])
                frame.add_data_id(image.data_id)
                db.write_frame(frame, use_frame_id=True)
                db.write_keypoints(image_id, colmap_from_opencv_pixels(feats.keypoints.astype(np.float64)).astype(np.float32))
                image_ids.append(image_id)
            by_first: dict[int, list[int]] = {}
            for i, j in pairs:
                by_first.setdefault(i, []).append(j)
            for i, partners in by_first.items():
                for j, m in zip(partners, matcher.match_many(features[i], [features[j] for j in partners]), strict=True):
                    if len(m):
                        db.write_matches(image_ids[i], image_ids[j], m.indices.astype(np.uint32))
        finally:
            db.close()
        pairs_file = root / "pairs.txt"
        pairs_file.write_text("".join(f"{names[i]} {names[j]}\n" for i, j in pairs))
        pycolmap.verify_matches(str(database), str(pairs_file))
        options = pycolmap.IncrementalPipelineOptions()
        options.random_seed = seed
        options.ba_refine_focal_length = False
        options.ba_refine_principal_point = False
        options.ba_refine_extra_params = False
        options.num_threads = 2
        (root / "sparse").mkdir()
        models = pycolmap.incremental_mapping(str(database), str(root), str(root / "sparse"), options)
    if not models:
        raise MapError(
            "SfM registered no images: the frames do not overlap enough",
            hint="give poses (--pose-topic, --tf-frames or --poses) or a recording with more overlap",
        )
    best = max(models.values(), key=lambda r: r.num_reg_images())
    by_id = {iid: i for i, iid in enumerate(image_ids)}
    poses: list[Pose | None] = [None] * len(names)
    for image_id, image in best.images.items():
        if image.has_pose and image_id in by_id:
            poses[by_id[image_id]] = Pose.from_pycolmap(image.cam_from_world()).inverse()
    return SfmResult(poses, int(best.num_points3D()), len(models))
