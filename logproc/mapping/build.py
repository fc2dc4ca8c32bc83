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
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from logproc.errors import MapError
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
from logproc.progress import Progress, estimate_frames
from logproc.provenance import content_digest, versions
from logproc.recipes import Recipe
from logproc.records import PoseSample
from logproc.timings import Timings

#: the recipe sections a map depends on: maps are named and reused after them
MAP_SECTIONS = ("features", "matching", "enhance", "map", "retrieval")


@dataclass(frozen=True)
class MapBuild:
    """What ``build_map`` did; ``frames_dropped`` the frames the reader lost, ``warnings``
    what went wrong while reading."""

    map_dir: Path
    statistics: MapStatistics
    frames_skipped_no_pose: int
    timings_s: dict[str, float]
    reused: bool
    frames_dropped: int = 0
    warnings: tuple[str, ...] = ()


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
    poses_key = "" if sfm else _poses_key(options)
    reused = _reusable(map_dir, digest, fingerprint, poses_key) if not overwrite else None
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
            rec, track, enhancer, recipe, map_dir,
            sfm=sfm, tolerance_ns=pose_tolerance_ns, max_gap_ns=pose_max_gap_ns,
            overwrite=overwrite, quiet=quiet, timings=timings,
        )
        read = rec.report()
    read_warnings = tuple(f"{recording}: {w}" for w in read.warnings())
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
    _check_map(recording, frames, len(xyz), len(pair_list), int(sum(len(m) for m in matches)))
    stats = statistics(rec_colmap, len(pair_list), int(sum(len(m) for m in matches)))
    skipped = extracted.skipped + int(sfm_info.get("frames_not_registered", 0))
    info = {
        "fingerprint": fingerprint,
        "config": recipe.to_dict(),
        "input": {"path": str(recording), "sha256": digest, "poses": poses_key},
        "versions": versions(),
        "statistics": stats.to_json(),
        "frames_skipped_no_pose": skipped,
        "read": {"frames_dropped": read.frames_dropped(), "warnings": list(read_warnings)},
        "poses": {"source": "sfm", **sfm_info} if sfm else {"source": "recording"},
        "enhancer": enhancer.describe() if enhancer is not None else {"method": "none"},
        "timings_s": dict(timings.seconds),
    }
    save_map(map_dir, frames, rec_colmap, point_index, xyz, rgb, info)
    if observer is not None:
        observer.log_map(xyz, rgb, [f.world_from_cam for f in frames], [f.stamp_ns for f in frames])
    return MapBuild(map_dir, stats, skipped, dict(timings.seconds), False, read.frames_dropped(), read_warnings)


#: fewer 3-D points than this cannot localize anything (PnP needs s = 50 inliers)
MIN_MAP_POINTS = 50


def _check_map(recording: Path, frames: Sequence[MapFrame], points: int, pairs: int, matches: int) -> None:
    """Refuse a map that cannot localize, saying why: poses that do not move, no matches."""
    centres = np.stack([f.world_from_cam.translation for f in frames])
    baseline = float(np.max(np.linalg.norm(centres - centres[0], axis=1)))
    if points >= MIN_MAP_POINTS:
        return
    if baseline <= 1e-6 * max(1.0, float(np.max(np.abs(centres)))):
        why, hint = "the map poses do not move: no baseline to triangulate from", "check the pose topic or TUM file (every pose is the same)"
    elif matches == 0:
        why, hint = f"no verified matches in {pairs} frame pairs", "check that the frames overlap and that the poses belong to these images"
    else:
        why, hint = f"{matches} verified matches give only {points} 3-D points", "check the poses (world_from_cam of the optical frame) and the intrinsics"
    raise MapError(f"{why}; a map needs at least {MIN_MAP_POINTS} points", path=recording, hint=hint)


def _poses_key(options: ReadOptions) -> str:
    """What, besides the recording, decides the map poses (pose file, topic, TF pair,
    extrinsic): a map built with others is rebuilt. "" for the defaults (maps built before
    the key was recorded keep being reused)."""
    parts: list[str] = []
    if options.pose_file is not None:
        pose_file = Path(options.pose_file)
        parts.append("file:" + (content_digest(pose_file) if pose_file.is_file() else str(pose_file)))
    if options.pose_topic is not None:
        parts.append("topic:" + options.pose_topic)
    if options.tf_frames is not None:
        parts.append("tf:" + " ".join(options.tf_frames))
    extrinsic = options.extrinsic
    if extrinsic.mode != "auto":
        parts.append("extrinsic:" + extrinsic.mode + (f":{extrinsic.frame}" if extrinsic.frame else ""))
        if extrinsic.body_from_cam is not None:
            parts.append(" ".join(f"{v:.12g}" for v in extrinsic.body_from_cam.matrix[:3].reshape(-1)))
    return ";".join(parts)


def _reusable(map_dir: Path, digest: str, fingerprint: str, poses_key: str = "") -> MapBuild | None:
    """The finished map in ``map_dir`` when it was built from this input and configuration."""
    if not (map_dir / "map.json").is_file():
        return None
    try:
        info = read_map_json(map_dir)
        given = info.get("input", {})
        if given.get("sha256") != digest or info.get("fingerprint") != fingerprint or given.get("poses", "") != poses_key:
            return None
        stats = MapStatistics.from_json(info.get("statistics"), map_dir / "map.json")
    except MapError:
        return None  # a damaged map is rebuilt
    return MapBuild(map_dir, stats, int(info.get("frames_skipped_no_pose", 0)), {}, True)


def _pose_samples(rec: Recording, options: ReadOptions, *, sfm: bool) -> list[PoseSample]:
    if sfm:
        return []
    return list(rec.camera_poses())  # world_from_cam: the pose file or topic, with the extrinsic


def _extract(
    rec: Recording,
    track: PoseTrack,
    enhancer: Enhancer | None,
    recipe: Recipe,
    map_dir: Path,
    *,
    sfm: bool,
    tolerance_ns: int,
    max_gap_ns: int,
    overwrite: bool,
    quiet: bool,
    timings: Timings,
) -> _Extracted:
    """Enhance and extract every frame that has a pose (cached in ``features.h5`` by image
    name and image digest, so a rebuild from another recording does not reuse them)."""
    extractor = make_extractor(recipe.features)
    out = _Extracted([], [], [], 0)
    with FeatureCache(
        map_dir / "features.h5", config_fingerprint(recipe.features), mode="w" if overwrite else "a",
        config=recipe.features.to_dict(),
    ) as cache, Progress("map: features", total=estimate_frames(rec), estimated=True, quiet=quiet) as progress:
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
            map_frame = MapFrame(
                len(out.frames) + 1, namer(frame.stamp_ns), frame.stamp_ns, frame.log_time_ns, pose, frame.camera
            )
            key = map_frame.image_name
            image = frame.rgb()
            if enhancer is not None:
                with timings.clock("enhance"):
                    image = enhancer.enhance(image)
            with timings.clock("features"):
                digest = frame.content_digest()
                if cache.holds(key, digest):
                    feats = cache.get(key)
                else:
                    feats = extractor.extract(image)
                    cache.put(key, feats, source=digest)
            if recipe.map.keep_images:
                save_image(map_dir / "images" / key, image)
            out.frames.append(map_frame)
            out.features.append(feats)
            out.colors.append(sample_colors(image, feats.keypoints))
            progress.advance()
        cache.keep_only(f.image_name for f in out.frames)
    return out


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
