"""Building a map: the one place that knows the order of the map steps.

    posed frames -> (enhance) -> features -> retrieval index -> pairs -> verified matches
                 -> triangulation (poses fixed) -> point bundle adjustment -> MAP_DIR

Poses come from the recording (a pose topic or TF), a TUM file, or incremental SfM of the
images alone. Work already done is kept (features and matches are cached in MAP_DIR) and a
map built from the same input and configuration is reused unless ``overwrite``.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from logproc.errors import LogprocError, MapError
from logproc.frontend import retrieve
from logproc.frontend.enhance.apply import Enhancer, recipe_enhancer
from logproc.frontend.feature_cache import FeatureCache, FrameNamer
from logproc.frontend.features import Features, config_fingerprint, make_extractor
from logproc.frontend.matching import make_matcher
from logproc.geometry import Pose
from logproc.io.image_files import save_image
from logproc.io.recording import ReadOptions, Recording
from logproc.mapping.bundle import bundle_adjust_points, drop_bad_points
from logproc.mapping.pairs import covisible_pairs, match_pairs, temporal_pairs
from logproc.mapping.poses import PoseTrack
from logproc.mapping.store import MapFrame, MapStatistics, read_map_json, save_map
from logproc.mapping.triangulation import (
    point_index_from_reconstruction,
    sample_colors,
    statistics,
    to_reconstruction,
    track_colors,
    triangulate_map,
)
from logproc.observer import Observer
from logproc.progress import Progress
from logproc.provenance import content_digest, versions
from logproc.recipes import Recipe
from logproc.records import PoseSample
from logproc.timings import Timings

#: the recipe sections a map depends on: maps are named and reused after them
MAP_SECTIONS = ("features", "matching", "enhance", "map", "retrieval")


@dataclass(frozen=True)
class MapBuild:
    map_dir: Path
    statistics: MapStatistics
    frames_skipped_no_pose: int
    timings_s: dict[str, float]
    reused: bool


@dataclass
class _Extracted:
    """The posed frames of the mapping recording with their features and keypoint colours."""

    frames: list[MapFrame]
    features: list[Features]
    colors: list[NDArray[np.uint8]]
    skipped: int


def map_fingerprint(recipe: Recipe, *, sfm: bool = False) -> str:
    """Names a map after the configuration that shapes it."""
    return recipe.fingerprint(*MAP_SECTIONS) + ("-sfm" if sfm else "")


def build_map(
    recording: Path,
    map_dir: Path,
    recipe: Recipe,
    options: ReadOptions | None = None,
    *,
    overwrite: bool = False,
    quiet: bool = False,
    observer: Observer | None = None,
    pose_tolerance_ns: int = 20_000_000,
    pose_max_gap_ns: int = 500_000_000,
    sfm: bool = False,
) -> MapBuild:
    """Build a map from a posed mapping recording (poses from a topic or a TUM file), or with
    ``sfm`` from the images alone (incremental SfM: scale and frame as SfM leaves them)."""
    options = options or ReadOptions()
    recording, map_dir = Path(recording), Path(map_dir)
    timings = Timings()
    digest = content_digest(recording)
    fingerprint = map_fingerprint(recipe, sfm=sfm)
    reused = _reusable(map_dir, digest, fingerprint) if not overwrite else None
    if reused is not None:
        return reused
    map_dir.mkdir(parents=True, exist_ok=True)

    use_topic_poses = options.pose_file is None and not sfm
    with options.open(recording, with_poses=use_topic_poses) as rec:
        track = PoseTrack(_pose_samples(rec, options, sfm=sfm))
        if not len(track) and not sfm:
            raise MapError(
                "the mapping recording has no poses",
                path=recording,
                hint="give --pose-topic, --tf-frames PARENT CHILD or --poses FILE.tum",
            )
        enhancer = recipe_enhancer(recipe.enhance, [recording], map_dir / "cache", seed=recipe.seed, quiet=quiet)
        extracted = _extract(
            rec, track, enhancer, recipe, map_dir, digest,
            sfm=sfm, tolerance_ns=pose_tolerance_ns, max_gap_ns=pose_max_gap_ns,
            overwrite=overwrite, quiet=quiet, timings=timings,
        )
    if len(extracted.frames) < 2:
        raise MapError(
            f"only {len(extracted.frames)} frames have a pose: a map needs at least 2",
            path=recording,
            hint="check the pose topic / TUM file covers the images' stamps",
        )

    sfm_info: dict[str, Any] = {}
    if sfm:
        extracted, sfm_info = _poses_by_sfm(extracted, recipe, map_dir, quiet, timings)
    frames, features = extracted.frames, extracted.features

    with timings.clock("retrieval"):
        index = retrieve.build_retrieval(
            features, [f.name for f in frames], recipe.retrieval.descriptor, seed=recipe.seed,
            **recipe.retrieval.descriptor_params(),
        )
        retrieve.save_retrieval(map_dir / "retrieval.npz", index.descriptor, index.descriptors, index.names)
        db = index.descriptors.astype(np.float64)

    pairs = temporal_pairs(len(frames), recipe.map.neighbours)
    pairs |= covisible_pairs(frames, db @ db.T, recipe.map.covisible_pairs, pairs)
    pair_list = sorted(pairs)
    matcher = make_matcher(recipe.matching, recipe.features.extractor, name=recipe.map.matcher)
    matches = match_pairs(
        frames, features, pair_list, matcher,
        max_epipolar_error_px=recipe.map.max_epipolar_error_px,
        cache_path=map_dir / "cache" / f"matches-{fingerprint}-{digest[:12]}.h5",
        quiet=quiet, timings=timings,
    )

    with timings.clock("triangulation"):
        tri = triangulate_map(
            frames,
            features,
            pair_list,
            matches,
            max_reprojection_error_px=recipe.map.max_reprojection_error_px,
            min_triangulation_angle_deg=recipe.map.min_triangulation_angle_deg,
            min_track_length=recipe.map.min_track_length,
        )
        rec_colmap = to_reconstruction(frames, features, tri, track_colors(tri, extracted.colors))
        if len(tri.points_xyz):
            bundle_adjust_points(rec_colmap)
            drop_bad_points(rec_colmap, recipe.map.max_reprojection_error_px)
    point_index, xyz, rgb = point_index_from_reconstruction(rec_colmap, frames, features)
    stats = statistics(rec_colmap, len(pair_list), int(sum(len(m) for m in matches)))
    skipped = extracted.skipped + int(sfm_info.get("frames_not_registered", 0))
    info = {
        "fingerprint": fingerprint,
        "config": recipe.to_dict(),
        "input": {"path": str(recording), "sha256": digest},
        "versions": versions(),
        "statistics": stats.to_json(),
        "frames_skipped_no_pose": skipped,
        "poses": {"source": "sfm", **sfm_info} if sfm else {"source": "recording"},
        "enhancer": enhancer.describe() if enhancer is not None else {"method": "none"},
        "timings_s": dict(timings.seconds),
    }
    save_map(map_dir, frames, rec_colmap, point_index, xyz, rgb, info)
    if observer is not None:
        observer.log_map(xyz, rgb, [f.world_from_cam for f in frames], [f.stamp_ns for f in frames])
    return MapBuild(map_dir, stats, skipped, dict(timings.seconds), False)


def _reusable(map_dir: Path, digest: str, fingerprint: str) -> MapBuild | None:
    """The finished map in ``map_dir`` when it was built from this input and configuration."""
    if not (map_dir / "map.json").is_file():
        return None
    info = read_map_json(map_dir)
    if info.get("input", {}).get("sha256") != digest or info.get("fingerprint") != fingerprint:
        return None
    stats = MapStatistics(**info["statistics"])
    return MapBuild(map_dir, stats, int(info.get("frames_skipped_no_pose", 0)), {}, True)


def _pose_samples(rec: Recording, options: ReadOptions, *, sfm: bool) -> list[PoseSample]:
    if sfm:
        return []
    if options.pose_file is not None:
        from logproc.io.pose_files import read_tum

        return read_tum(options.pose_file)
    return list(rec.poses())


def _extract(
    rec: Recording,
    track: PoseTrack,
    enhancer: Enhancer | None,
    recipe: Recipe,
    map_dir: Path,
    digest: str,
    *,
    sfm: bool,
    tolerance_ns: int,
    max_gap_ns: int,
    overwrite: bool,
    quiet: bool,
    timings: Timings,
) -> _Extracted:
    """Enhance and extract (cached in ``features.h5``) every frame that has a pose."""
    extractor = make_extractor(recipe.features)
    out = _Extracted([], [], [], 0)
    # The cache records its input: features of another recording with the same stamps
    # must not be reused.
    cache_config = {**recipe.features.to_dict(), "input_sha256": digest}
    cache_path = map_dir / "features.h5"
    fresh = overwrite or not _cache_holds(cache_path, digest)
    with FeatureCache(
        cache_path, config_fingerprint(recipe.features), mode="w" if fresh else "a", config=cache_config
    ) as cache, Progress("map: features", total=rec.expected_frames(), quiet=quiet) as progress:
        namer = FrameNamer()
        for frame in rec.frames():
            pose: Pose | None = (
                Pose.identity()  # a placeholder until SfM gives the frame its pose
                if sfm
                else track.at(frame.stamp_ns, tolerance_ns=tolerance_ns, max_gap_ns=max_gap_ns)
            )
            if pose is None or frame.camera is None:
                out.skipped += 1
                progress.advance(note="no pose")
                continue
            name = namer(frame.stamp_ns)
            image = frame.rgb()
            if enhancer is not None:
                with timings.clock("enhance"):
                    image = enhancer.enhance(image)
            with timings.clock("features"):
                if name in cache:
                    feats = cache.get(name)
                else:
                    feats = extractor.extract(image)
                    cache.put(name, feats)
            if recipe.map.keep_images:
                save_image(map_dir / "images", name, image)
            out.frames.append(
                MapFrame(len(out.frames) + 1, name, frame.stamp_ns, frame.log_time_ns, pose, frame.camera)
            )
            out.features.append(feats)
            out.colors.append(sample_colors(image, feats.keypoints))
            progress.advance()
    return out


def _cache_holds(cache_path: Path, digest: str) -> bool:
    """Whether the feature cache at ``cache_path`` was made from the input ``digest``."""
    if not cache_path.is_file():
        return True
    try:
        with FeatureCache(cache_path, None, mode="r") as cache:
            return cache.config.get("input_sha256") == digest
    except LogprocError:  # a damaged cache is rebuilt
        return False


def _poses_by_sfm(
    extracted: _Extracted, recipe: Recipe, map_dir: Path, quiet: bool, timings: Timings
) -> tuple[_Extracted, dict[str, Any]]:
    """The frames SfM registers, with their SfM poses; the others are dropped."""
    from logproc.mapping.sfm import sequential_pairs, sfm_poses

    frames, features = extracted.frames, extracted.features
    index = retrieve.build_retrieval(
            features, [f.name for f in frames], recipe.retrieval.descriptor, seed=recipe.seed,
            **recipe.retrieval.descriptor_params(),
        )
    db = index.descriptors.astype(np.float64)
    pairs = sequential_pairs(len(frames), recipe.map.neighbours, db @ db.T, recipe.map.covisible_pairs)
    if not quiet:
        print(f"map: SfM of {len(frames)} frames from {len(pairs)} pairs (pycolmap incremental mapper)", file=sys.stderr)
    with timings.clock("sfm"):
        result = sfm_poses(
            [f.name for f in frames], [f.camera for f in frames], features, pairs,
            make_matcher(recipe.matching, recipe.features.extractor, name=recipe.map.matcher),
            seed=recipe.seed, work_dir=map_dir,
        )
    keep = [i for i, p in enumerate(result.world_from_cam) if p is not None]
    kept: list[MapFrame] = [
        dataclasses.replace(frames[i], image_id=k + 1, world_from_cam=pose)
        for k, (i, pose) in enumerate((i, p) for i, p in enumerate(result.world_from_cam) if p is not None)
    ]
    info = {
        "frames_registered": len(keep),
        "frames_not_registered": len(frames) - len(keep),
        "models": result.num_models,
        "scale_and_frame": "as SfM leaves them: arbitrary scale, world = an SfM camera frame",
    }
    out = _Extracted(kept, [features[i] for i in keep], [extracted.colors[i] for i in keep], extracted.skipped)
    return out, info
