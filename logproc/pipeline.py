"""The pipeline: the only place that knows the order of the stages.

    map:      frames + poses -> (enhance) -> features -> pairs -> matches -> triangulation -> MAP_DIR
    localize: frames -> (enhance) -> features -> retrieve -> global match -> temporal -> refine
              -> LocalizationResult per frame -> output MCAP

Caches (named after their configuration) make a rerun skip finished work; a killed run
resumes from them. Stages know nothing of the CLI or the viewer: an optional
:class:`Observer` receives what a viewer shows.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from logproc.errors import LocalizationError, MapError
from logproc.geometry import Pose
from logproc.io.recording import ReadOptions, Recording
from logproc.lru import LruLoader
from logproc.progress import Progress
from logproc.provenance import content_digest, versions
from logproc.recipes import Recipe
from logproc.records import Frame, ImuSample, LocalizationResult, LocalizationStatus, PoseSample
from logproc.stages.feature_cache import FeatureCache
from logproc.stages.features import (
    Extractor,
    ExtractorConfig,
    Features,
    config_fingerprint,
    make_extractor,
)
from logproc.stages.mapping import (
    FrameNamer,
    Map,
    MapFrame,
    MapStatistics,
    bundle_adjust_points,
    covisible_pairs,
    load_map,
    point_index_from_reconstruction,
    read_map_json,
    sample_colors,
    save_map,
    statistics,
    temporal_pairs,
    to_reconstruction,
    track_colors,
    triangulate_map,
    verify_with_poses,
)
from logproc.stages.matching import Matcher, MatcherConfig, make_matcher
from logproc.stages.query import FrameState, QueryFrame, rotate_image, unrotate_keypoints
from logproc.trajectory import PoseTrack

if TYPE_CHECKING:
    from logproc.stages.plane import GroundPlane, ImuAtFrames


class Observer(Protocol):
    """What the pipeline tells a viewer (logproc.viz.RerunLogger implements it)."""

    def log_map(
        self,
        points_xyz: NDArray[np.float64],
        colors_rgb: NDArray[np.uint8],
        map_world_from_cam: Sequence[Pose],
        stamps_ns: Sequence[int],
    ) -> None: ...

    def log_frame(
        self,
        frame: Frame,
        result: LocalizationResult | None,
        *,
        keypoints_xy: NDArray[np.float64] | None = None,
        inlier_keypoints_xy: NDArray[np.float64] | None = None,
        enhanced: NDArray[np.uint8] | None = None,
    ) -> None: ...

    def log_trajectory(self, results: Sequence[LocalizationResult]) -> None: ...

    def log_imu(self, samples: Sequence[ImuSample]) -> None: ...

    def log_stats(self, results: Sequence[LocalizationResult]) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class RecordingOptions(ReadOptions):
    """Which streams of a recording to read and which part of it (see
    :class:`logproc.io.recording.ReadOptions`), and for a map, poses from a TUM file instead
    of a topic."""

    pose_file: Path | None = None

    def open(self, path: Path, *, with_poses: bool = False) -> Recording:
        from logproc.io import open_recording

        read = {f.name: getattr(self, f.name) for f in dataclasses.fields(ReadOptions)}
        if not with_poses:
            read.update(pose_topic=None, tf_frames=None)
        return open_recording(path, **read)


@dataclass
class Timings:
    """Seconds spent per stage (durations only: no wall-clock time reaches an output)."""

    seconds: dict[str, float] = field(default_factory=dict)

    def add(self, stage: str, seconds: float) -> None:
        self.seconds[stage] = self.seconds.get(stage, 0.0) + seconds

    def per_frame(self, frames: int) -> dict[str, float]:
        return {k: v / max(1, frames) for k, v in self.seconds.items()}


class _Clock:
    def __init__(self, timings: Timings, stage: str) -> None:
        self.timings, self.stage = timings, stage

    def __enter__(self) -> None:
        self.start = time.perf_counter()

    def __exit__(self, *exc: object) -> None:
        self.timings.add(self.stage, time.perf_counter() - self.start)


# --- shared pieces ------------------------------------------------------------------------


def extractor_config(recipe: Recipe) -> ExtractorConfig:
    return ExtractorConfig(
        name=recipe.features.extractor,
        max_keypoints=recipe.features.max_keypoints,
        resize_max=recipe.features.resize_max,
    )


def build_matcher(recipe: Recipe, name: str | None = None) -> Matcher:
    """The recipe's matcher, or the one ``name``d ("auto": the recipe's)."""
    chosen = recipe.matching.matcher if name in (None, "auto") else name
    return make_matcher(
        MatcherConfig(name=chosen, min_score=recipe.matching.min_score),
        recipe.features.extractor,
    )


class FrameEnhancer(Protocol):
    """The part of ``logproc.stages.enhance.Enhancer`` the pipeline uses."""

    def enhance(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]: ...

    def describe(self) -> dict[str, str]: ...


def build_enhancer(
    recipe: Recipe,
    training_recordings: Sequence[Path],
    work_dir: Path,
    *,
    quiet: bool,
    model: str | None = None,
) -> FrameEnhancer | None:
    """The recipe's enhancer (None for ``method = "none"``). A learned enhancer uses
    ``model``, else the recipe's model file, else is trained on ``training_recordings`` once
    and cached in ``work_dir``."""
    if recipe.enhance.method == "none":
        return None
    from logproc.stages import enhance

    train = enhance.TrainConfig(
        epochs=recipe.enhance.train_epochs, max_frames=recipe.enhance.train_max_frames, seed=recipe.seed
    )
    enhancer: FrameEnhancer = enhance.prepare_enhancer(
        recipe.enhance.method,
        model or recipe.enhance.model or None,
        train_on=list(training_recordings),
        work_dir=work_dir,
        train_config=train,
        quiet=quiet,
    )
    return enhancer


class WindowedFeatures:
    """Features of mission frames from HDF5 caches (one per frame: chunks may differ), with a
    small LRU in front, so memory stays flat along a mission."""

    def __init__(self, entries: Sequence[tuple[FeatureCache, str]], capacity: int = 256) -> None:
        self.entries = list(entries)
        self._kept: LruLoader[tuple[int, int], Features] = LruLoader(self._load, capacity)

        self._owned: list[FeatureCache] = []

    def add(self, cache: FeatureCache, name: str) -> None:
        self.entries.append((cache, name))

    def own(self, cache: FeatureCache) -> FeatureCache:
        """Close ``cache`` with this source."""
        self._owned.append(cache)
        return cache

    def close(self) -> None:
        for cache in self._owned:
            cache.close()
        self._owned.clear()

    def features(self, index: int, variant: int) -> Features:
        return self._kept((index, variant))

    def _load(self, key: tuple[int, int]) -> Features:
        index, variant = key
        cache, name = self.entries[index]
        return cache.get(variant_name(name, variant))


def variant_name(name: str, variant: int) -> str:
    """Cache key of a rotation variant of a frame's features."""
    return name if variant == 0 else f"{name}@rot{variant}"


def extract_variants(
    extractor: Extractor, image: NDArray[np.uint8], variants: Sequence[int]
) -> dict[int, Features]:
    """Features of the image rotated by each variant (degrees), keypoints in the unrotated image."""
    h, w = image.shape[:2]
    out = {}
    for v in variants:
        f = extractor.extract(np.ascontiguousarray(rotate_image(image, v)))
        kp = unrotate_keypoints(f.keypoints, v, w, h) if v else f.keypoints
        out[v] = Features(kp, f.scores, f.descriptors, (w, h))
    return out


# --- map ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class MapBuild:
    map_dir: Path
    statistics: MapStatistics
    frames_skipped_no_pose: int
    timings_s: dict[str, float]
    reused: bool


def build_map(
    recording: Path,
    map_dir: Path,
    recipe: Recipe,
    options: RecordingOptions | None = None,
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
    options = options or RecordingOptions()
    recording, map_dir = Path(recording), Path(map_dir)
    timings = Timings()
    digest = content_digest(recording)
    fingerprint = recipe.fingerprint("features", "matching", "enhance", "map", "retrieval")
    if sfm:
        fingerprint += "-sfm"
    if (map_dir / "map.json").is_file() and not overwrite:
        info = read_map_json(map_dir)
        if info.get("input", {}).get("sha256") == digest and info.get("fingerprint") == fingerprint:
            stats = MapStatistics(**info["statistics"])
            return MapBuild(map_dir, stats, int(info.get("frames_skipped_no_pose", 0)), {}, True)
    map_dir.mkdir(parents=True, exist_ok=True)

    with options.open(recording, with_poses=options.pose_file is None and not sfm) as rec:
        if sfm:
            pose_samples: list[PoseSample] = []
        elif options.pose_file is not None:
            from logproc.io.pose_files import read_tum

            pose_samples = read_tum(options.pose_file)
        else:
            pose_samples = list(rec.poses())
        track = PoseTrack(pose_samples)
        if not len(track) and not sfm:
            raise MapError(
                "the mapping recording has no poses",
                path=recording,
                hint="give --pose-topic, --tf-frames PARENT CHILD or --poses FILE.tum",
            )
        enhancer = build_enhancer(recipe, [recording], map_dir / "cache", quiet=quiet)
        ext_config = extractor_config(recipe)
        extractor = make_extractor(ext_config)
        frames: list[MapFrame] = []
        features: list[Features] = []
        colors: list[NDArray[np.uint8]] = []
        skipped = 0
        mode = "w" if overwrite else "a"
        cache_path = map_dir / "features.h5"
        with FeatureCache(cache_path, config_fingerprint(ext_config), mode=mode, config=ext_config.to_dict()) as cache, Progress(
            "map: features", quiet=quiet
        ) as progress:
            namer = FrameNamer()
            for frame in rec.frames():
                pose: Pose | None = (
                    Pose.identity()  # a placeholder until SfM gives the frame its pose
                    if sfm
                    else track.at(frame.stamp_ns, tolerance_ns=pose_tolerance_ns, max_gap_ns=pose_max_gap_ns)
                )
                if pose is None or frame.camera is None:
                    skipped += 1
                    continue
                name = namer(frame.stamp_ns)
                image = frame.rgb()
                if enhancer is not None:
                    with _Clock(timings, "enhance"):
                        image = enhancer.enhance(image)
                with _Clock(timings, "features"):
                    if name in cache:
                        feats = cache.get(name)
                    else:
                        feats = extractor.extract(image)
                        cache.put(name, feats)
                if recipe.map.keep_images:
                    from logproc.stages.plane import save_image

                    save_image(map_dir / "images", name, image)
                frames.append(
                    MapFrame(len(frames) + 1, name, frame.stamp_ns, frame.log_time_ns, pose, frame.camera)
                )
                features.append(feats)
                colors.append(sample_colors(image, feats.keypoints))
                progress.advance()
    if len(frames) < 2:
        raise MapError(
            f"only {len(frames)} frames have a pose: a map needs at least 2",
            path=recording,
            hint="check the pose topic / TUM file covers the images' stamps",
        )

    from logproc.stages import retrieve

    sfm_info: dict[str, Any] = {}
    if sfm:
        frames, features, colors, sfm_info = _poses_by_sfm(frames, features, colors, recipe, map_dir, quiet, timings)
        skipped += sfm_info["frames_not_registered"]

    with _Clock(timings, "retrieval"):
        params = {"num_clusters": recipe.retrieval.num_clusters} if recipe.retrieval.descriptor == "vlad" else {}
        index = retrieve.build_retrieval(
            features, [f.name for f in frames], recipe.retrieval.descriptor, seed=recipe.seed, **params
        )
        retrieve.save_retrieval(map_dir / "retrieval.npz", index.descriptor, index.descriptors, index.names)
        db = index.descriptors.astype(np.float64)

    pairs = temporal_pairs(len(frames), recipe.map.neighbours)
    pairs |= covisible_pairs(frames, db @ db.T, recipe.map.covisible_pairs, pairs)
    pair_list = sorted(pairs)
    matcher = build_matcher(recipe, recipe.map.matcher)
    matches = _match_pairs(frames, features, pair_list, matcher, recipe, map_dir, fingerprint, quiet, timings)

    with _Clock(timings, "triangulation"):
        tri = triangulate_map(
            frames,
            features,
            pair_list,
            matches,
            max_reprojection_error_px=recipe.map.max_reprojection_error_px,
            min_triangulation_angle_deg=recipe.map.min_triangulation_angle_deg,
            min_track_length=recipe.map.min_track_length,
        )
        rec_colmap = to_reconstruction(frames, features, tri, track_colors(tri, colors))
        if len(tri.points_xyz):
            bundle_adjust_points(rec_colmap)
            _drop_bad_points(rec_colmap, recipe.map.max_reprojection_error_px)
    point_index, xyz, rgb = point_index_from_reconstruction(rec_colmap, frames, features)
    stats = statistics(rec_colmap, len(pair_list), int(sum(len(m) for m in matches)))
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


def _poses_by_sfm(
    frames: list[MapFrame],
    features: list[Features],
    colors: list[NDArray[np.uint8]],
    recipe: Recipe,
    map_dir: Path,
    quiet: bool,
    timings: Timings,
) -> tuple[list[MapFrame], list[Features], list[NDArray[np.uint8]], dict[str, Any]]:
    """The frames SfM registers, with their SfM poses; the others are dropped."""
    from logproc.stages import retrieve
    from logproc.stages.sfm import sequential_pairs, sfm_poses

    params = {"num_clusters": recipe.retrieval.num_clusters} if recipe.retrieval.descriptor == "vlad" else {}
    index = retrieve.build_retrieval(features, [f.name for f in frames], recipe.retrieval.descriptor, seed=recipe.seed, **params)
    db = index.descriptors.astype(np.float64)
    pairs = sequential_pairs(len(frames), recipe.map.neighbours, db @ db.T, recipe.map.covisible_pairs)
    if not quiet:
        print(f"map: SfM of {len(frames)} frames from {len(pairs)} pairs (pycolmap incremental mapper)", file=sys.stderr)
    with _Clock(timings, "sfm"):
        result = sfm_poses(
            [f.name for f in frames], [f.camera for f in frames], features, pairs,
            build_matcher(recipe, recipe.map.matcher), seed=recipe.seed, work_dir=map_dir,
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
    return kept, [features[i] for i in keep], [colors[i] for i in keep], info


def _drop_bad_points(rec: Any, max_error_px: float) -> None:
    rec.update_point_3d_errors()
    for pid in list(rec.point3D_ids()):
        if rec.point3D(pid).error > max_error_px:
            rec.delete_point3D(pid)


def _match_pairs(
    frames: Sequence[MapFrame],
    features: Sequence[Features],
    pairs: Sequence[tuple[int, int]],
    matcher: Matcher,
    recipe: Recipe,
    map_dir: Path,
    fingerprint: str,
    quiet: bool,
    timings: Timings,
) -> list[NDArray[np.int64]]:
    """Match and verify every pair (cached in MAP_DIR/cache: a rebuild reuses them)."""
    import h5py

    by_first: dict[int, list[int]] = {}
    for i, j in pairs:
        by_first.setdefault(i, []).append(j)
    cache_path = map_dir / "cache" / f"matches-{fingerprint}.h5"
    cache_path.parent.mkdir(parents=True, exist_ok=True)
    result: dict[tuple[int, int], NDArray[np.int64]] = {}
    with h5py.File(cache_path, "a") as cache, Progress("map: matching", total=len(pairs), unit="pairs", quiet=quiet) as progress:
        for i, partners in by_first.items():
            todo = []
            for j in partners:
                key = f"{frames[i].name}/{frames[j].name}"
                if key in cache:
                    result[(i, j)] = np.asarray(cache[key], dtype=np.int64).reshape(-1, 2)
                else:
                    todo.append(j)
            if todo:
                with _Clock(timings, "matching"):
                    found = matcher.match_many(features[i], [features[j] for j in todo])
                for j, m in zip(todo, found, strict=True):
                    verified = verify_with_poses(
                        m.indices.astype(np.int64), features[i], features[j], frames[i], frames[j],
                        recipe.map.max_epipolar_error_px,
                    )
                    cache.create_dataset(f"{frames[i].name}/{frames[j].name}", data=verified)
                    result[(i, j)] = verified
                cache.flush()
            progress.advance(len(partners))
    return [result[p] for p in pairs]


# --- localize -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Localization:
    """What ``localize`` produced."""

    output: Path
    results: list[LocalizationResult]
    timings_s: dict[str, float]
    counts: dict[str, int]

    @property
    def num_frames(self) -> int:
        return len(self.results)


def open_map(map_dir: Path) -> Map:
    def load_features(path: Path, names: Sequence[str]) -> list[Features]:
        with FeatureCache(path, None, mode="r") as cache:
            missing = [n for n in names if n not in cache]
            if missing:
                raise MapError(f"features of {len(missing)} map frames missing", path=path)
            return [cache.get(n) for n in names]

    return load_map(map_dir, load_features)


def check_compatible(the_map: Map, recipe: Recipe) -> None:
    for section, keys in (("features", ("extractor", "max_keypoints", "resize_max")), ("enhance", ("method",))):
        built = the_map.config.get(section, {})
        wanted = recipe.to_dict()[section]
        for key in keys:
            if built.get(key) == wanted[key]:
                continue
            raise LocalizationError(
                f"the map was built with {section}.{key} = {built.get(key)!r}, the recipe asks for {wanted[key]!r}",
                path=the_map.directory,
                hint="rebuild the map with this recipe, or use the recipe the map was built with",
            )


def _ground_of(the_map: Map, recipe: Recipe) -> tuple[GroundPlane | None, str]:
    """The map's ground plane for the plane stage, or None and why it cannot run."""
    from logproc.stages.plane import fit_ground_plane

    config = recipe.plane
    ground = fit_ground_plane(
        the_map.points_xyz, the_map.centres_xyz, tolerance=config.tolerance,
        min_fraction=config.min_plane_fraction, seed=recipe.seed,
    )
    if ground is None:
        return None, f"the map is not flat (fewer than {config.min_plane_fraction:.0%} of its points on one plane)"
    if not (the_map.directory / "images").is_dir():
        return None, "the map keeps no images: rebuild it with [map] keep_images = true"
    return ground, ""


@dataclass
class Localizer:
    """What localization loads once: the map, its retrieval index, the networks.

    Picklable parts (``the_map``, ``index``) can be shipped to workers and the rest rebuilt
    there with :meth:`from_parts`."""

    recipe: Recipe
    the_map: Map
    index: Any  # logproc.stages.retrieve.RetrievalIndex
    extractor: Extractor
    matcher: Matcher
    enhancer: FrameEnhancer | None
    variants: list[int]
    #: the map's ground plane when the plane stage can run on it, else None and why not
    ground: GroundPlane | None = None
    ground_missing_why: str = ""

    @staticmethod
    def load(map_dir: Path, recipe: Recipe, *, mission: Path, cache_dir: Path, quiet: bool) -> Localizer:
        from logproc.stages import retrieve

        the_map = open_map(map_dir)
        check_compatible(the_map, recipe)
        index = retrieve.load_retrieval(Path(map_dir) / "retrieval.npz")
        return Localizer.from_parts(recipe, the_map, index, mission=mission, cache_dir=cache_dir, quiet=quiet)

    @staticmethod
    def from_parts(
        recipe: Recipe, the_map: Map, index: Any, *, mission: Path, cache_dir: Path, quiet: bool
    ) -> Localizer:
        # Map and mission must see the same enhancer: features are compared across them.
        map_model = the_map.info.get("enhancer", {}).get("model") if recipe.enhance.method == "learned" else None
        ground, why = _ground_of(the_map, recipe) if recipe.plane.mode != "off" else (None, "plane stage off")
        return Localizer(
            recipe=recipe,
            the_map=the_map,
            index=index,
            extractor=make_extractor(extractor_config(recipe)),
            matcher=build_matcher(recipe),
            enhancer=build_enhancer(recipe, [mission], cache_dir, quiet=quiet, model=map_model),
            variants=sorted({v % 360 for v in recipe.features.query_rotations_deg} | {0}),
            ground=ground,
            ground_missing_why=why,
        )

    def feature_cache_name(self, chunk: int | None = None) -> str:
        """The mission feature cache's file name for this recipe and enhancer."""
        return feature_cache_name(self.recipe, chunk, enhancer=self.enhancer)

    def feature_cache(self, path: Path, *, overwrite: bool) -> FeatureCache:
        config = extractor_config(self.recipe)
        return FeatureCache(
            path, config_fingerprint(config), mode="w" if overwrite else "a", config=config.to_dict()
        )


def feature_cache_name(recipe: Recipe, chunk: int | None = None, *, enhancer: FrameEnhancer | None = None) -> str:
    """The mission feature cache's file name, after its configuration (and chunk).

    A learned ``enhancer``'s description (its model file's hash included) is part of the name:
    the recipe names no model when the map trains its own, and a map rebuilt with another
    model must not reuse features of images the old one enhanced.
    """
    stem = f"features-{recipe.fingerprint('features', 'enhance')}"
    if enhancer is not None and recipe.enhance.method == "learned":
        described = json.dumps(enhancer.describe(), sort_keys=True).encode()
        stem += f"-enhancer{hashlib.sha256(described).hexdigest()[:8]}"
    return f"{stem}.h5" if chunk is None else f"{stem}-chunk{chunk:04d}.h5"


@dataclass
class GlobalPhase:
    """The per-frame (independent) part of localization for a run of frames."""

    frames: list[QueryFrame]
    states: list[FrameState]
    feature_file: Path
    timings_s: dict[str, float]


def localize_frames(
    loc: Localizer,
    frames: Iterable[Frame],
    cache: FeatureCache,
    *,
    mission: Path,
    quiet: bool = False,
    observer: Observer | None = None,
    label: str = "localize: global matching",
) -> GlobalPhase:
    """Enhance, extract (cached), retrieve and globally match each frame: independent per
    frame, so runs of frames can go to different workers."""
    from logproc.stages.global_match import global_match

    timings = Timings()
    queries: list[QueryFrame] = []
    states: list[FrameState] = []
    source = WindowedFeatures([])
    recipe = loc.recipe
    with Progress(label, quiet=quiet) as progress:
        namer = FrameNamer()
        for frame in frames:
            if frame.camera is None:
                raise LocalizationError(
                    "mission frames have no intrinsics",
                    path=mission,
                    hint="give --camera-info-topic or --calibration FILE.yaml",
                )
            name = namer(frame.stamp_ns)
            query = QueryFrame(len(queries), name, frame.stamp_ns, frame.log_time_ns, frame.frame_id, frame.camera)
            queries.append(query)
            source.add(cache, name)
            image = frame.rgb()
            if loc.enhancer is not None:
                with _Clock(timings, "enhance"):
                    image = loc.enhancer.enhance(image)
            if loc.ground is not None:  # kept only where the plane stage can run
                from logproc.stages.plane import save_image

                with _Clock(timings, "plane"):
                    save_image(kept_images_dir(cache.path), name, image)
            with _Clock(timings, "features"):
                todo = [v for v in loc.variants if variant_name(name, v) not in cache]
                if todo:
                    for v, f in extract_variants(loc.extractor, image, todo).items():
                        cache.put(variant_name(name, v), f)
            with _Clock(timings, "retrieval"):
                scores = {}
                for v in loc.variants:
                    idx, sim = loc.index.query([source.features(query.index, v)], recipe.retrieval.top_k)
                    scores[v] = (idx[0], sim[0])
            with _Clock(timings, "global_match"):
                state = global_match(query, source, scores, loc.the_map, loc.matcher, recipe.global_match, seed=recipe.seed)
            states.append(state)
            if observer is not None:
                observer.log_frame(
                    frame,
                    state.to_result(query),
                    keypoints_xy=source.features(query.index, 0).keypoints.astype(np.float64),
                    inlier_keypoints_xy=state.link_xy if state.localized else None,
                    enhanced=image if loc.enhancer is not None else None,
                )
            progress.advance(note=f"{sum(s.localized for s in states)} anchors")
    return GlobalPhase(queries, states, cache.path, dict(timings.seconds))


def kept_images_dir(feature_file: Path) -> Path:
    """Where localization keeps the mission's (enhanced) images for the plane stage."""
    return feature_file.parent / "images"


@dataclass(frozen=True)
class PlaneInputs:
    """What the plane stage needs beyond features: each frame's kept image and what the IMU
    says at each frame (gravity, gyro attitude; None where there is no IMU)."""

    image_paths: list[Path]
    imu: ImuAtFrames


def plane_inputs_for(
    recipe: Recipe, frames: Sequence[QueryFrame], feature_files: Sequence[Path], rec: Recording
) -> PlaneInputs | None:
    """The plane stage's inputs (None when the recipe turns it off): each frame's image kept
    beside its feature cache, and the IMU at each frame (one streaming pass over it)."""
    if recipe.plane.mode == "off":
        return None
    from logproc.stages.plane import ImuAtFrames, imu_at_frames

    imu = (
        imu_at_frames([q.stamp_ns for q in frames], rec.imu())
        if rec.detected().imu is not None
        else ImuAtFrames.none(len(frames))
    )
    paths = [kept_images_dir(f) / f"{q.name}.jpg" for q, f in zip(frames, feature_files, strict=True)]
    return PlaneInputs(paths, imu)


def plane_phase(
    loc: Localizer, frames: Sequence[QueryFrame], states: list[FrameState], inputs: PlaneInputs, *, quiet: bool
) -> dict[str, Any]:
    """The plane stage on the frames still failed (in place); what it did, for the metadata."""
    from logproc.stages import plane as plane_stage

    config = loc.recipe.plane
    the_map = loc.the_map
    info: dict[str, Any] = {"mode": config.mode}
    if all(s.localized for s in states):
        return {**info, "ran": False, "why": "every frame localized"}
    ground = loc.ground
    if ground is None:
        if config.mode == "on":
            raise LocalizationError(f"plane stage: {loc.ground_missing_why}", path=the_map.directory)
        return {**info, "ran": False, "why": loc.ground_missing_why}
    images_dir = the_map.directory / "images"
    localizer = plane_stage.PlaneLocalizer(
        ground,
        [f.world_from_cam.inverse() for f in the_map.frames],
        [f.camera for f in the_map.frames],
        LruLoader[int, NDArray[np.uint8]](
            lambda j: plane_stage.load_image(images_dir / f"{the_map.frames[j].name}.jpg"), 16
        ),
        loc.extractor,
        loc.matcher,
        config,
        seed=loc.recipe.seed,
    )
    images = LruLoader[int, NDArray[np.uint8]](lambda i: plane_stage.load_image(inputs.image_paths[i]), 8)
    with contextlib.ExitStack() as stack:
        progress = stack.enter_context(Progress("localize: plane", quiet=quiet, unit="tries"))
        adjusting: list[Progress] = []  # started when the adjustment starts (its rate and ETA)

        def on_adjust_frame(total: int) -> None:
            if not adjusting:
                progress.close()
                adjusting.append(stack.enter_context(Progress("localize: plane adjustment", total, quiet=quiet)))
            adjusting[0].advance()

        counts = plane_stage.plane_localize(
            frames, states, images, inputs.imu, localizer,
            on_frame=lambda i, added: progress.advance(note=f"{sum(s.localized for s in states)} localized"),
            on_adjust_frame=on_adjust_frame,
        )
    return {
        **info, "ran": True, **counts,
        "plane": {"normal_xyz": ground.normal_xyz.tolist(), "origin_xyz": ground.origin_xyz.tolist(),
                  "inlier_fraction": ground.inlier_fraction, "camera_height": ground.camera_height},
    }


def sequential_phase(
    loc: Localizer,
    frames: Sequence[QueryFrame],
    states: list[FrameState],
    source: WindowedFeatures,
    *,
    quiet: bool = False,
    plane: PlaneInputs | None = None,
    report: dict[str, Any] | None = None,
) -> dict[str, float]:
    """Plane stage (when inputs are given and the recipe asks), temporal matching and
    refinement over the whole mission (in place on ``states``); ``report`` gets what the
    plane stage and the anchor reinforcement did."""
    from logproc.stages.refine import refine
    from logproc.stages.temporal import reinforce_anchors, temporal_match

    timings = Timings()
    recipe = loc.recipe
    if recipe.plane.mode != "off" and plane is not None:
        with _Clock(timings, "plane"):
            done = plane_phase(loc, frames, states, plane, quiet=quiet)
        if report is not None:
            report["plane"] = done
    if recipe.temporal.enabled:
        with _Clock(timings, "temporal"), Progress("localize: temporal", quiet=quiet, unit="passes") as progress:
            temporal_match(
                frames, states, source, loc.the_map, loc.matcher, recipe.temporal, recipe.global_match,
                map_frames=recipe.temporal.map_frames, seed=recipe.seed,
                on_pass=lambda it, new, left: progress.advance(note=f"+{new}, {left} left"),
            )
            if recipe.temporal.reinforce_below > 0:
                reinforced = reinforce_anchors(
                    frames, states, source, loc.the_map, loc.matcher, recipe.temporal, recipe.global_match,
                    seed=recipe.seed,
                )
                if report is not None:
                    report["temporal"] = {"reinforced_anchors": reinforced}
    if recipe.refine.enabled:
        with _Clock(timings, "refine"):
            refine(frames, states, source, loc.the_map, loc.matcher, recipe.refine, recipe.temporal,
                   recipe.global_match, seed=recipe.seed)
    return dict(timings.seconds)


def merge_phases(phases: Sequence[GlobalPhase]) -> tuple[list[QueryFrame], list[FrameState], WindowedFeatures]:
    """Concatenate per-chunk results (in time order) into one mission, renumbering frames.
    The source opens the chunks' feature caches read-only: close it when done."""
    frames: list[QueryFrame] = []
    states: list[FrameState] = []
    caches: dict[Path, FeatureCache] = {}
    source = WindowedFeatures([])
    for phase in phases:
        if phase.feature_file not in caches:
            caches[phase.feature_file] = source.own(FeatureCache(phase.feature_file, None, mode="r"))
        for q, st in zip(phase.frames, phase.states, strict=True):
            frames.append(dataclasses.replace(q, index=len(frames)))
            states.append(st)
            source.add(caches[phase.feature_file], q.name)
    return frames, states, source


def finish_localization(
    loc: Localizer,
    frames: Sequence[QueryFrame],
    states: list[FrameState],
    output: Path,
    *,
    mission: Path,
    map_dir: Path,
    timings: Timings,
    copy_input: Any = None,
    stages: Mapping[str, Any] | None = None,
) -> Localization:
    """Results per frame -> the output MCAP (temp file + rename), with config, timings and
    what optional stages did (``stages``: JSON-able per stage name)."""
    from logproc.io import write_results

    results = [s.to_result(f) for f, s in zip(frames, states, strict=True)]
    counts = {status.value: sum(r.status is status for r in results) for status in LocalizationStatus}
    metadata = _output_metadata(loc.recipe, mission, map_dir, timings, len(frames), counts)
    if stages:
        metadata["logproc.stages"] = {k: json.dumps(v, sort_keys=True) for k, v in stages.items()}
    with _Clock(timings, "write"):
        write_results(output, results, copy_input=copy_input, metadata=metadata)
    return Localization(output, results, dict(timings.seconds), counts)


def localize(
    mission: Path,
    map_dir: Path,
    output: Path,
    recipe: Recipe,
    options: RecordingOptions | None = None,
    *,
    copy_input: bool = False,
    cache_dir: Path | None = None,
    overwrite: bool = False,
    quiet: bool = False,
    observer: Observer | None = None,
) -> Localization:
    """Localize every frame of a mission recording against a map; write the output MCAP."""
    options = options or RecordingOptions()
    mission, map_dir, output = Path(mission), Path(map_dir), Path(output)
    cache_dir = Path(cache_dir) if cache_dir is not None else output.with_name(output.name + ".cache")
    cache_dir.mkdir(parents=True, exist_ok=True)
    timings = Timings()
    with _Clock(timings, "load_map"):
        loc = Localizer.load(map_dir, recipe, mission=mission, cache_dir=cache_dir, quiet=quiet)
    if observer is not None:
        m = loc.the_map
        observer.log_map(m.points_xyz, m.points_rgb, [f.world_from_cam for f in m.frames], [f.stamp_ns for f in m.frames])
    imu: list[ImuSample] = []
    with options.open(mission) as rec, loc.feature_cache(cache_dir / loc.feature_cache_name(), overwrite=overwrite) as cache:
        phase = localize_frames(loc, rec.frames(), cache, mission=mission, quiet=quiet, observer=observer)
        if not phase.frames:
            raise LocalizationError("the mission recording has no camera frames", path=mission)
        for stage, seconds in phase.timings_s.items():
            timings.add(stage, seconds)
        source = WindowedFeatures([])
        for q in phase.frames:
            source.add(cache, q.name)
        plane_inputs = None
        if recipe.plane.mode != "off":
            with _Clock(timings, "plane"):
                plane_inputs = plane_inputs_for(recipe, phase.frames, [cache.path] * len(phase.frames), rec)
        report: dict[str, Any] = {}
        sequential = sequential_phase(
            loc, phase.frames, phase.states, source, quiet=quiet, plane=plane_inputs, report=report
        )
        for stage, seconds in sequential.items():
            timings.add(stage, seconds)
        if observer is not None and rec.detected().imu:
            imu = list(rec.imu())
        result = finish_localization(
            loc, phase.frames, phase.states, output, mission=mission, map_dir=map_dir,
            timings=timings, copy_input=rec if copy_input else None, stages=report,
        )
    if observer is not None:
        observer.log_trajectory(result.results)
        observer.log_stats(result.results)
        if imu:
            observer.log_imu(imu)
    return result


def _output_metadata(
    recipe: Recipe, mission: Path, map_dir: Path, timings: Timings, frames: int, counts: Mapping[str, int]
) -> dict[str, dict[str, str]]:
    return {
        "logproc.config": {"recipe": json.dumps(recipe.to_dict(), sort_keys=True)},
        "logproc.versions": versions(),
        "logproc.inputs": {
            "mission": str(mission),
            "mission_sha256": content_digest(mission),
            "map": str(map_dir),
            "map_fingerprint": str(read_map_json(map_dir).get("fingerprint", "")),
        },
        "logproc.timings": {
            "frames": str(frames),
            **{f"{k}_s": f"{v:.4f}" for k, v in timings.seconds.items()},
            **{f"{k}_s_per_frame": f"{v:.4f}" for k, v in timings.per_frame(frames).items()},
        },
        "logproc.counts": {k: str(v) for k, v in counts.items()},
    }


# --- a whole case -------------------------------------------------------------------------


@dataclass(frozen=True)
class CaseRun:
    """One map + localize run (the benchmark runner's unit)."""

    output: Path
    map_dir: Path
    timings_s: dict[str, float]
    num_frames: int


def run_case(
    map_recording: Path,
    query_recording: Path,
    recipe: str | Recipe,
    work_dir: Path,
    *,
    quiet: bool = True,
    overwrite: bool = False,
    map_root: Path | None = None,
) -> CaseRun:
    """Build (or reuse) the map, localize the query recording; per-stage seconds included.

    Maps go to ``map_root`` (default ``work_dir``) named after their configuration, so runs
    of recipes that differ only after mapping share one map."""
    from logproc.recipes import load_recipe

    the_recipe = load_recipe(recipe) if isinstance(recipe, str) else recipe
    work_dir = Path(work_dir)
    root = Path(map_root) if map_root is not None else work_dir
    map_dir = root / f"map-{the_recipe.fingerprint('features', 'matching', 'enhance', 'map', 'retrieval')}"
    start = time.perf_counter()
    built = build_map(Path(map_recording), map_dir, the_recipe, overwrite=overwrite, quiet=quiet)
    map_seconds = time.perf_counter() - start
    output = work_dir / f"{the_recipe.name}.mcap"
    loc = localize(Path(query_recording), map_dir, output, the_recipe, overwrite=overwrite, quiet=quiet)
    timings = {f"map_{k}": v for k, v in built.timings_s.items()}
    timings["map_total"] = map_seconds
    timings.update(loc.timings_s)
    timings["localize_total"] = sum(loc.timings_s.values())
    return CaseRun(output, map_dir, timings, loc.num_frames)
