"""Localizing a mission: the one place that knows the order of the localization stages.

    per frame:      (enhance) -> features (+ rotated variants) -> retrieve -> global match
    whole mission:  anchor consensus -> plane (flat ground) -> temporal match -> anchor
                    reinforcement -> refine -> pose consensus
                    -> a LocalizationResult per frame -> output MCAP

The per-frame part (:func:`global_phase`) is independent per frame, so runs of frames can go
to different workers (``logproc.batch``); :func:`finish_mission` takes their phases in time
order and does the rest once. :func:`localize` is both, in one process; the CLI, the batch
runner and the benchmark all localize through these two functions.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from logproc.errors import LocalizationError
from logproc.frontend.feature_cache import FeatureCache, FrameNamer
from logproc.frontend.features import Features
from logproc.geometry import Camera, FloatArray, angle_between_deg
from logproc.io.base import ReadReport
from logproc.io.recording import ReadOptions, Recording
from logproc.io.results import FrameAnnotations
from logproc.localization.config import ConsensusConfig
from logproc.localization.decisions import judges_gravity, run_decisions
from logproc.localization.imu import ImuAtFrames, mission_imu
from logproc.localization.imu_checks import anchors_up, gyro_outliers, judged_ups, tilted_poses
from logproc.localization.levelling import level_poses, levelling_gravity
from logproc.localization.localizer import Localizer
from logproc.localization.mission_features import WindowedFeatures, extract_variants, variant_name
from logproc.localization.state import FeatureSource, FrameState, QueryFrame, ranked_map_frames
from logproc.mapping.store import read_map_json
from logproc.observer import Observer
from logproc.progress import Progress, estimate_frames
from logproc.provenance import content_digest, versions
from logproc.recipes import Recipe
from logproc.records import Frame, ImuSample, LocalizationResult, LocalizationStatus
from logproc.timings import Timings


@dataclass(frozen=True)
class Localization:
    """What a localization produced. ``results`` has one entry per frame, read or not: frames
    the reader dropped are failed, stage ``read`` (``dropped`` counts them); ``read_warnings``
    says what went wrong while reading."""

    output: Path
    results: list[LocalizationResult]
    timings_s: dict[str, float]
    counts: dict[str, int]
    dropped: int = 0
    warnings: tuple[str, ...] = ()

    @property
    def num_frames(self) -> int:
        return len(self.results)


@dataclass
class GlobalPhase:
    """The per-frame part of localization for a run of frames; their features are in
    ``feature_file``."""

    frames: list[QueryFrame]
    states: list[FrameState]
    feature_file: Path
    timings_s: dict[str, float]
    #: what the reader lost or skipped in these frames' time range
    read: ReadReport = field(default_factory=ReadReport)
    warnings: list[str] = field(default_factory=list)
    #: frames per stage that settled them (tracking, global_match, lost) and rotated retries
    counts: dict[str, int] = field(default_factory=dict)


def localize(
    mission: Path,
    map_dir: Path,
    output: Path,
    recipe: Recipe,
    options: ReadOptions | None = None,
    *,
    copy_input: bool = False,
    annotate: bool = False,
    cache_dir: Path | None = None,
    overwrite: bool = False,
    quiet: bool = False,
    observer: Observer | None = None,
) -> Localization:
    """Localize every frame of a mission recording against a map; write the output MCAP
    (``annotate``: with each frame's keypoints, inliers and matched map points)."""
    options = options or ReadOptions()
    mission, map_dir, output = Path(mission), Path(map_dir), Path(output)
    cache_dir = Path(cache_dir) if cache_dir is not None else output.with_name(output.name + ".cache")
    cache_dir.mkdir(parents=True, exist_ok=True)
    timings = Timings()
    with timings.clock("load_map"):
        loc = Localizer.load(map_dir, recipe, mission=mission, cache_dir=cache_dir, quiet=quiet)
    if observer is not None:
        m = loc.the_map
        observer.log_map(m.points_xyz, m.points_rgb, [f.world_from_cam for f in m.frames], [f.stamp_ns for f in m.frames])
    with options.open(mission) as rec, loc.feature_cache(cache_dir / loc.feature_cache_name(), overwrite=overwrite) as cache:
        phase = global_phase(
            loc, rec.frames(), cache, mission=mission, quiet=quiet, observer=observer, total=estimate_frames(rec)
        )
        phase.read = rec.report()
    return finish_mission(
        loc, [phase], mission=mission, options=options, output=output, map_dir=map_dir,
        copy_input=copy_input, annotate=annotate, quiet=quiet, observer=observer, timings=timings,
    )


def global_phase(
    loc: Localizer,
    frames: Iterable[Frame],
    cache: FeatureCache,
    *,
    mission: Path,
    quiet: bool = False,
    observer: Observer | None = None,
    label: str = "localize: global matching",
    total: int | None = None,
) -> GlobalPhase:
    """Enhance, extract (cached), track or retrieve and globally match each frame.

    Where no frame's matching depends on the frame before (no tracking, no prior frames, no
    rotated retry) and the CPU gives several threads, frames are globally matched side by
    side, one numeric thread each (the small matrix products of matching gain little from
    more), with the same results as one after the other."""
    workers = _frame_workers(loc)
    if workers > 1:
        return _parallel_global_phase(
            loc, frames, cache, workers, mission=mission, quiet=quiet, observer=observer, label=label, total=total
        )
    built = _Built(_Lost(loc.recipe.global_match.lost_after, loc.recipe.global_match.lost_stride))
    timings, queries, states, source = built.timings, built.queries, built.states, built.source
    recipe, lost, warnings, counts = loc.recipe, built.lost, built.warnings, built.counts
    with Progress(label, total=total, estimated=True, quiet=quiet) as progress:
        namer = FrameNamer()
        for frame in frames:
            query, image = _read_frame(loc, frame, namer, queries, source, cache, warnings, timings, mission)
            name = query.name
            digest = frame.content_digest()
            later = recipe.features.rotate_on_failure
            _extract(loc, cache, name, image, digest, [0] if later else loc.variants, timings)
            state = _tracked(loc, queries, states, source, timings)
            if state is None and lost.skip():
                state = FrameState(stage="lost")
            if state is None:
                prior = _prior_frames(states, recipe.global_match.prior_frames)
                state = _global(loc, query, source, [0] if later else loc.variants, timings, prior)
                if later and not state.localized and len(loc.variants) > 1:
                    turned = [v for v in loc.variants if v != 0]
                    _extract(loc, cache, name, image, digest, turned, timings)
                    again = _global(loc, query, source, turned, timings, prior)
                    counts["turned"] += 1
                    if again.localized or again.best_failed_inliers > state.best_failed_inliers:
                        state = again
            built.take(loc, frame, query, state, image, observer, progress)
    return GlobalPhase(queries, states, cache.path, dict(timings.seconds), warnings=warnings, counts=counts)


@dataclass
class _Built:
    """What the global phase builds frame by frame: its timings, the queries, their states,
    the features' window, lost mode, warnings, and frames per stage that settled them (with
    ``turned``: rotated retries)."""

    lost: _Lost
    timings: Timings = field(default_factory=Timings)
    queries: list[QueryFrame] = field(default_factory=list)
    states: list[FrameState] = field(default_factory=list)
    source: WindowedFeatures = field(default_factory=lambda: WindowedFeatures([]))
    warnings: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=lambda: {"turned": 0})

    def take(
        self, loc: Localizer, frame: Frame, query: QueryFrame, state: FrameState, image: NDArray[np.uint8],
        observer: Observer | None, progress: Progress,
    ) -> None:
        """Frame ``query``'s final state of the phase."""
        self.counts[state.stage] = self.counts.get(state.stage, 0) + 1
        self.lost.update(state)
        self.states.append(state)
        if observer is not None:
            observer.log_frame(
                frame,
                state.to_result(query),
                keypoints_xy=self.source.features(query.index, 0).keypoints.astype(np.float64),
                inlier_keypoints_xy=state.link_xy if state.localized else None,
                enhanced=image if loc.enhancer is not None else None,
                inlier_points_xyz=state.link_xyz if state.localized else None,
            )
        progress.advance(note=f"{sum(s.localized for s in self.states)} anchors")


def _read_frame(
    loc: Localizer, frame: Frame, namer: FrameNamer, queries: list[QueryFrame], source: WindowedFeatures,
    cache: FeatureCache, warnings: list[str], timings: Timings, mission: Path,
) -> tuple[QueryFrame, NDArray[np.uint8]]:
    """The next frame as a query (appended to ``queries``, its features' name added to
    ``source``) and its image, enhanced and, where the plane stage can run, kept."""
    if frame.camera is None:
        raise LocalizationError(
            "mission frames have no intrinsics",
            path=mission,
            hint="give --camera-info-topic or --calibration FILE.yaml",
        )
    if not queries:
        warnings.extend(camera_warnings(frame.camera, [f.camera for f in loc.the_map.frames]))
    name = namer(frame.stamp_ns)
    query = QueryFrame(len(queries), name, frame.stamp_ns, frame.log_time_ns, frame.frame_id, frame.camera)
    queries.append(query)
    source.add(cache, name)
    image = frame.rgb()
    if loc.enhancer is not None:
        with timings.clock("enhance"):
            image = loc.enhancer.enhance(image)
    if loc.ground is not None:
        from logproc.io.image_files import save_image
        from logproc.localization.plane.phase import kept_images_dir

        with timings.clock("plane"):
            save_image(kept_images_dir(cache.path) / f"{name}.jpg", image)
    return query, image


#: most frames matched side by side (beyond, the interpreter's lock is the limit)
_MAX_FRAME_WORKERS = 4


def _frame_workers(loc: Localizer) -> int:
    """How many frames global matching may run side by side: 1 where a frame's matching
    depends on the frames before it or the device is not the CPU, else the numeric threads
    this process was given (at most :data:`_MAX_FRAME_WORKERS`)."""
    import torch

    recipe = loc.recipe
    if (
        recipe.tracking.enabled
        or recipe.global_match.prior_frames > 0
        or recipe.features.rotate_on_failure
        or getattr(loc.matcher, "device", torch.device("cpu")).type != "cpu"
    ):
        return 1
    return max(1, min(_MAX_FRAME_WORKERS, torch.get_num_threads()))


class _Fetched:
    """A frame's features taken from the mission's feature window beforehand, so that a
    matching thread never touches the window (not thread-safe) while the reader fills it."""

    def __init__(self, index: int, features: Mapping[int, Features]) -> None:
        self.index, self._features = index, dict(features)

    def features(self, index: int, variant: int) -> Features:
        assert index == self.index
        return self._features[variant]

    def has(self, index: int, variant: int) -> bool:
        return index == self.index and variant in self._features


def _parallel_global_phase(
    loc: Localizer,
    frames: Iterable[Frame],
    cache: FeatureCache,
    workers: int,
    *,
    mission: Path,
    quiet: bool,
    observer: Observer | None,
    label: str,
    total: int | None,
) -> GlobalPhase:
    """:func:`global_phase` with up to ``workers`` frames in global matching at once: the
    frames are read, enhanced and extracted here in order, matched in a thread pool, and their
    results taken back in order. Lost mode decides a frame's skip only once every frame whose
    result could change that decision is back, so the frames matched are those of the
    sequential run. The matching stages' seconds (summed over the threads) are scaled to the
    time this thread waited for them, so that stage seconds still add up to wall time."""
    import collections
    from concurrent.futures import Future, ThreadPoolExecutor

    import torch

    built = _Built(_Lost(loc.recipe.global_match.lost_after, loc.recipe.global_match.lost_stride))
    timings, queries, states, source = built.timings, built.queries, built.states, built.source
    lost, warnings, counts = built.lost, built.warnings, built.counts
    Outcome = tuple[FrameState, Timings, dict[int, Features]]
    pending: collections.deque[tuple[Frame, QueryFrame, NDArray[np.uint8], str, Future[Outcome]]]
    pending = collections.deque()

    def work(query: QueryFrame, image: NDArray[np.uint8], cached: dict[int, Features], skip: bool) -> Outcome:
        """Extract what the cache lacks, then match (unless lost mode skips the frame); the
        new features go into the cache from the reading thread."""
        own = Timings()  # one per frame: merged in order by the reading thread
        todo = [v for v in loc.variants if v not in cached]
        with own.clock("features"):
            new = extract_variants(loc.extractor, image, todo) if todo else {}
        if skip:
            return FrameState(stage="lost"), own, new
        return _global(loc, query, _Fetched(query.index, {**cached, **new}), loc.variants, own), own, new

    matching = Timings()  # summed over the threads
    waited = 0.0

    def settle(progress: Progress) -> None:
        nonlocal waited
        frame, query, image, digest, future = pending.popleft()
        start = time.perf_counter()
        state, spent, new = future.result()
        waited += time.perf_counter() - start
        matching.merge(spent.seconds)
        for v, f in new.items():
            cache.put(variant_name(query.name, v), f, source=digest)
        built.take(loc, frame, query, state, image, observer, progress)

    threads = torch.get_num_threads()
    torch.set_num_threads(max(1, threads // workers))
    try:
        with Progress(label, total=total, estimated=True, quiet=quiet) as progress, ThreadPoolExecutor(workers) as pool:
            namer = FrameNamer()
            for frame in frames:
                query, image = _read_frame(loc, frame, namer, queries, source, cache, warnings, timings, mission)
                name = query.name
                digest = frame.content_digest()
                cached = {
                    v: cache.get(variant_name(name, v)) for v in loc.variants if cache.holds(variant_name(name, v), digest)
                }
                if lost.undecided(len(pending)):  # take the frames still out back first
                    while pending:
                        settle(progress)
                pending.append((frame, query, image, digest, pool.submit(work, query, image, cached, lost.skip())))
                while len(pending) > workers:
                    settle(progress)
            while pending:
                settle(progress)
    finally:
        torch.set_num_threads(threads)
    summed = sum(matching.seconds.values())
    timings.merge({k: v * waited / summed for k, v in matching.seconds.items()} if summed > 0 else matching.seconds)
    return GlobalPhase(queries, states, cache.path, dict(timings.seconds), warnings=warnings, counts=counts)


def _extract(
    loc: Localizer, cache: FeatureCache, name: str, image: NDArray[np.uint8], digest: str,
    variants: Sequence[int], timings: Timings,
) -> None:
    """Features of the frame's rotation ``variants`` into the cache, unless there already."""
    with timings.clock("features"):
        todo = [v for v in variants if not cache.holds(variant_name(name, v), digest)]
        if todo:
            for v, f in extract_variants(loc.extractor, image, todo).items():
                cache.put(variant_name(name, v), f, source=digest)


def _prior_frames(states: Sequence[FrameState], count: int) -> list[int]:
    """The ``count`` map frames that gave the previous frame the most inliers (none when it
    did not localize)."""
    if count <= 0 or not states or not states[-1].localized:
        return []
    return ranked_map_frames(states[-1].map_support)[:count]


def _global(
    loc: Localizer, query: QueryFrame, source: FeatureSource, variants: Sequence[int], timings: Timings,
    prior: Sequence[int] = (),
) -> FrameState:
    """Retrieval and global matching of the frame's rotation ``variants`` (``prior`` map
    frames first)."""
    from logproc.localization.global_match import global_match

    recipe = loc.recipe
    with timings.clock("retrieval"):
        scores = {}
        for v in variants:
            idx, sim = loc.index.query([source.features(query.index, v)], recipe.retrieval.top_k)
            scores[v] = (idx[0], sim[0])
    with timings.clock("global_match"):
        state = global_match(
            query, source, scores, loc.the_map, loc.matcher, recipe.global_match, seed=recipe.seed, prior=prior
        )
    if state.status is LocalizationStatus.ANCHOR and loc.points is not None and recipe.global_match.densify_frames > 0:
        from logproc.localization.densify import densified

        with timings.clock("densify"):
            state = densified(query, source.features(query.index, state.variant), state, loc.the_map, loc.points,
                              recipe.global_match, seed=recipe.seed)
    return state


def _tracked(
    loc: Localizer, frames: Sequence[QueryFrame], states: Sequence[FrameState], source: WindowedFeatures,
    timings: Timings,
) -> FrameState | None:
    """The last frame of ``frames`` tracked from the ones before it, or None (tracking off, no
    prediction, or no pose that passes the guards)."""
    if loc.points is None or not loc.recipe.tracking.enabled:
        return None
    from logproc.localization.tracking import predict, track_frame

    config = loc.recipe.tracking
    frame = frames[-1]
    predicted = predict(frames, states, frame.index, config.max_gap)
    if predicted is None:
        return None
    previous = next((s for s in reversed(states) if s.localized), None)
    with timings.clock("tracking"):
        return track_frame(
            frame, source.features(frame.index, 0), predicted, loc.the_map, loc.points, loc.matcher, config,
            loc.recipe.global_match, support=previous.map_support if previous else None, seed=loc.recipe.seed,
        )


class _Lost:
    """After ``after`` frames in a row that nothing localized, global matching runs on every
    ``stride``-th frame only, until one localizes: failing frames must stay cheap. The frames
    skipped are failed (stage ``lost``); the whole-mission stages still try them."""

    def __init__(self, after: int, stride: int) -> None:
        self.after, self.stride = after, stride
        self.failed_in_row = 0

    def skip(self) -> bool:
        if self.after <= 0 or self.failed_in_row < self.after:
            return False
        return (self.failed_in_row - self.after) % self.stride != self.stride - 1

    def update(self, state: FrameState) -> None:
        self.failed_in_row = 0 if state.localized else self.failed_in_row + 1

    def undecided(self, unknown: int) -> bool:
        """Whether the next frame's skip depends on the ``unknown`` frames before it whose
        results are not back yet (each could fail, or reset the count)."""
        return self.after > 0 and self.failed_in_row + unknown >= self.after


def finish_mission(
    loc: Localizer,
    phases: Sequence[GlobalPhase],
    *,
    mission: Path,
    options: ReadOptions,
    output: Path,
    map_dir: Path,
    copy_input: bool = False,
    annotate: bool = False,
    quiet: bool = False,
    observer: Observer | None = None,
    timings: Timings | None = None,
) -> Localization:
    """The whole-mission part after the per-frame ``phases`` (in time order): plane stage,
    temporal matching, refinement, then the output MCAP (temp file + rename); ``annotate``
    adds each frame's keypoints, inliers and matched points to it."""
    timings = timings if timings is not None else Timings()
    for phase in phases:
        timings.merge(phase.timings_s)
    frames, states, source = merge_phases(phases)
    if not frames:
        raise LocalizationError("the mission recording has no camera frames", path=mission)
    imu_samples: list[ImuSample] = []
    try:
        with options.open(mission) as rec:
            report: dict[str, Any] = {"per_frame": _summed([p.counts for p in phases])}
            has_imu = rec.detected().imu is not None
            decided = run_decisions(loc, has_imu=has_imu, imu_axes_known=has_imu and rec.imu_axes_known())
            with timings.clock("imu"):
                imu = (
                    mission_imu([q.stamp_ns for q in frames], rec, loc.recipe.imu.up_window_s)
                    if loc.recipe.plane.mode != "off" or judges_gravity(loc) or loc.recipe.imu.max_gyro_deg > 0
                    else ImuAtFrames.none(len(frames))
                )
            if loc.recipe.plane.mode != "off":
                from logproc.localization.plane.phase import plane_inputs_for

                plane = plane_inputs_for(frames, [p.feature_file for p in phases for _ in p.frames], imu)
            else:
                plane = None
            timings.merge(sequential_phase(loc, frames, states, source, quiet=quiet, plane=plane, imu=imu, report=report))
            if observer is not None and rec.detected().imu:
                imu_samples = list(rec.imu())
            result = write_localization(
                loc, frames, states, output, mission=mission, map_dir=map_dir, timings=timings,
                copy_input=rec if copy_input else None, stages=report, decisions=decided,
                read=[p.read for p in phases],
                warnings=[*(w for p in phases for w in p.warnings), *_new_notes(mission, rec, phases)],
                annotations=_annotations(frames, states, source) if annotate else None,
            )
    finally:
        source.close()
    if observer is not None:
        observer.log_trajectory(result.results)
        observer.log_stats(result.results)
        if imu_samples:
            observer.log_imu(imu_samples)
    return result


def _new_notes(mission: Path, rec: Recording, phases: Sequence[GlobalPhase]) -> list[str]:
    """What this pass over the mission noted that the phases' reads did not (the IMU's frame
    and its merge, read for the plane stage), for the output's warnings."""
    known = {n for p in phases for n in p.read.notes}
    return [f"{mission}: {n}" for n in rec.report().notes if n not in known]


def sequential_phase(
    loc: Localizer,
    frames: Sequence[QueryFrame],
    states: list[FrameState],
    source: WindowedFeatures,
    *,
    quiet: bool = False,
    plane: Any = None,
    imu: ImuAtFrames | None = None,
    report: dict[str, Any] | None = None,
) -> dict[str, float]:
    """Plane stage (given its inputs), temporal matching and refinement over the whole
    mission, in place on ``states``, between the pose checks (gravity and gyro with ``imu``,
    then the consensus), then the poses levelled by gravity (``[imu] level_sigma_deg``);
    ``report`` gets what the optional stages did."""
    from logproc.localization.refine import refine
    from logproc.localization.temporal import reinforce_anchors, temporal_match

    timings = Timings()
    recipe = loc.recipe
    report = report if report is not None else {}
    consensus = recipe.consensus
    known = imu is not None and imu.axes_known  # IMU axes assumed, not known: judge nothing by them
    ups = judged_ups(imu, recipe.imu.min_up_span_s) if imu is not None and known and judges_gravity(loc) else None
    attitudes = imu.attitude if imu is not None and known and recipe.imu.max_gyro_deg > 0 else None
    up = None
    if ups is not None:
        assert loc.ground is not None
        up = anchors_up(states, ups, loc.ground.normal_xyz, recipe.imu.max_tilt_deg, recipe.imu.max_slope_deg)
        report["gravity"] = {
            "up_xyz": None if up is None else up.tolist(),
            "slope_deg": None if up is None else angle_between_deg(up, loc.ground.normal_xyz),
            "anchors_dropped": 0 if up is None else len(drop_tilted(loc, states, ups, up, anchors_only=True)),
        }
    if attitudes is not None:
        report["gyro"] = {"anchors_dropped": len(drop_turned(loc, states, attitudes, anchors_only=True))}
    if consensus.anchors_reach > 0:
        report["consensus"] = {"anchors_dropped": len(drop_outliers(states, consensus, anchors_only=True))}

    def plane_stage() -> dict[str, Any]:
        """The plane stage on the frames failed now (timed); what it did."""
        from logproc.localization.plane.phase import plane_phase

        with timings.clock("plane"):
            return plane_phase(loc, frames, states, plane, quiet=quiet)

    if recipe.plane.mode != "off" and plane is not None:
        report["plane"] = plane_stage()
    if recipe.temporal.enabled:
        with timings.clock("temporal"), Progress("localize: temporal", quiet=quiet, unit="passes") as progress:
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
                report["temporal"] = {"reinforced_anchors": reinforced}
    if recipe.refine.enabled:
        with timings.clock("refine"):
            refine(frames, states, source, loc.the_map, loc.matcher, recipe.refine, recipe.temporal,
                   recipe.global_match, seed=recipe.seed)

    def final_checks(into: dict[str, Any]) -> int:
        """Every pose judged by gravity, the gyro and the consensus (what each dropped into
        ``into``); how many were dropped."""
        dropped = 0
        if ups is not None:
            tilted = 0 if up is None else len(drop_tilted(loc, states, ups, up, anchors_only=False))
            into.setdefault("gravity", {})["poses_dropped"] = tilted
            dropped += tilted
        if attitudes is not None:
            turned = len(drop_turned(loc, states, attitudes, anchors_only=False))
            into.setdefault("gyro", {})["poses_dropped"] = turned
            dropped += turned
        if consensus.final_reach > 0:
            outliers = len(drop_outliers(states, consensus, anchors_only=False))
            into.setdefault("consensus", {})["poses_dropped"] = outliers
            dropped += outliers
            if consensus.stretches:
                stretch = len(drop_stretches(states, consensus))
                into["consensus"]["stretch_poses_dropped"] = stretch
                dropped += stretch
        return dropped

    dropped = final_checks(report)
    if dropped and recipe.plane.retry_dropped and report.get("plane", {}).get("ran"):
        # the plane stage ran while those frames still had (wrong) poses: it never tried them
        retry: dict[str, Any] = {"frames": dropped, "plane": plane_stage()}
        final_checks(retry)
        report["plane_retry"] = retry
    if ups is not None and up is not None and imu is not None and recipe.imu.level_sigma_deg > 0:
        # last, after every check: no stage builds on a levelled pose, so none can be led astray
        assert loc.ground is not None  # the map's up came from it
        gravity = levelling_gravity(recipe.imu, loc.ground.normal_xyz, [f.stamp_ns for f in frames], states, imu, ups)
        report["gravity"]["levelling_up_xyz"] = None if gravity is None else gravity.world_up.tolist()
        if gravity is not None:
            report["gravity"]["poses_levelled"] = len(level_poses(states, gravity, stages=LEVELLED_STAGES))
    return dict(timings.seconds)


#: the stages whose poses are levelled by gravity: not the plane stage's (its adjustment ties
#: them to the mission's own matches and the gyro; an up the anchors misjudge would bend them all)
LEVELLED_STAGES = frozenset({"global_match", "tracking", "temporal", "refine"})


def drop_tilted(
    loc: Localizer, states: list[FrameState], ups: Sequence[FloatArray | None], world_up: FloatArray, *, anchors_only: bool
) -> list[int]:
    """Poses that lean from the IMU's up (:func:`~logproc.localization.imu_checks.tilted_poses`;
    ``world_up`` (3,) the map's, :func:`~logproc.localization.imu_checks.anchors_up`) made
    failed, in place, stage ``gravity``; their indices."""
    dropped = tilted_poses(states, ups, world_up, loc.recipe.imu.max_tilt_deg, anchors_only=anchors_only)
    _fail(states, dropped, "gravity")
    return dropped


def drop_turned(loc: Localizer, states: list[FrameState], attitudes: Sequence[FloatArray | None], *, anchors_only: bool) -> list[int]:
    """Poses the gyro contradicts against most poses around them
    (:func:`~logproc.localization.imu_checks.gyro_outliers`) made failed, in place, stage
    ``gyro``; their indices."""
    config = loc.recipe.imu
    dropped = gyro_outliers(states, attitudes, config.max_gyro_deg, config.gyro_reach, anchors_only=anchors_only)
    _fail(states, dropped, "gyro")
    return dropped


def drop_outliers(states: list[FrameState], config: ConsensusConfig, *, anchors_only: bool) -> list[int]:
    """Short runs of poses that break the motion of the frames around them
    (:func:`~logproc.localization.motion.outlier_poses`, within ``config.anchors_reach`` or
    ``config.final_reach`` frames) made failed, in place, stage ``consensus`` (after the
    anchors' check, the later stages may localize them again); their indices."""
    from logproc.localization.motion import outlier_poses

    dropped = outlier_poses(
        states, config.anchors_reach if anchors_only else config.final_reach, anchors_only=anchors_only,
        max_run=config.max_run, max_steps=config.max_steps, min_shift=config.min_shift, max_turn_deg=config.max_turn_deg,
    )
    _fail(states, dropped, "consensus")
    return dropped


def drop_stretches(states: list[FrameState], config: ConsensusConfig) -> list[int]:
    """The weaker of two long stretches of poses that contradict each other
    (:func:`~logproc.localization.motion.conflicting_stretches`, within ``config.final_reach``
    frames) made failed, in place, stage ``consensus``; their indices."""
    from logproc.localization.motion import conflicting_stretches

    dropped = conflicting_stretches(
        states, config.final_reach, min_length=config.max_run + 1, max_steps=config.max_steps,
        min_shift=config.min_shift, max_turn_deg=config.max_turn_deg,
    )
    _fail(states, dropped, "consensus")
    return dropped


def _fail(states: list[FrameState], indices: Sequence[int], stage: str) -> None:
    """Frames ``indices`` made failed by the check ``stage``, in place (their inliers kept for
    diagnostics)."""
    for i in indices:
        s = states[i]
        states[i] = FrameState(stage=stage, num_matches=s.num_matches, variant=s.variant, best_failed_inliers=s.num_inliers)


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


def write_localization(
    loc: Localizer,
    frames: Sequence[QueryFrame],
    states: list[FrameState],
    output: Path,
    *,
    mission: Path,
    map_dir: Path,
    timings: Timings,
    copy_input: Recording | None = None,
    stages: Mapping[str, Any] | None = None,
    read: Sequence[ReadReport] = (),
    warnings: Sequence[str] = (),
    annotations: Mapping[int, FrameAnnotations] | None = None,
    decisions: Mapping[str, str] | None = None,
) -> Localization:
    """Results per frame -> the output MCAP, with config, timings, what optional stages did
    (``stages``: JSON-able per stage name) and what the reader lost (``read``: a failed
    result for each frame it dropped, merged in log_time order)."""
    from logproc.io import write_results

    results = [s.to_result(f) for f, s in zip(frames, states, strict=True)]
    unread = _unread_results(read, first_index=len(frames))
    if unread:
        results = sorted([*results, *unread], key=lambda r: r.log_time_ns)
    counts = {status.value: sum(r.status is status for r in results) for status in LocalizationStatus}
    said = (*(f"{mission}: {w}" for report in read for w in report.warnings()), *dict.fromkeys(warnings))
    metadata = _output_metadata(loc.recipe, mission, map_dir, timings, len(frames), counts)
    metadata["logproc.read"] = {
        "frames_dropped": str(sum(r.frames_dropped() for r in read)),
        "frames_without_result": str(sum(r.lost_frames for r in read)),
    }
    metadata["logproc.warnings"] = {"warnings": json.dumps(list(said))}
    if decisions:
        metadata["logproc.decisions"] = dict(decisions)
    if stages:
        metadata["logproc.stages"] = {k: json.dumps(v, sort_keys=True) for k, v in stages.items()}
    with timings.clock("write"):
        write_results(output, results, copy_input=copy_input, metadata=metadata, annotations=annotations)
    dropped = sum(r.frames_dropped() for r in read)
    return Localization(output, results, dict(timings.seconds), counts, dropped, said)


def camera_warnings(mission: Camera, map_cameras: Sequence[Camera], tolerance: float = 0.1) -> list[str]:
    """A warning when the mission's intrinsics match none of the map's within ``tolerance``
    (relative focal length) at the same image size: if both recordings come from one camera,
    one calibration is wrong, and every pose with it."""
    if not map_cameras:
        return []
    for cam in map_cameras:
        scale = mission.width / cam.width
        if abs(mission.height / cam.height - scale) > 1e-3:
            continue
        if abs(mission.fx / (cam.fx * scale) - 1) <= tolerance and abs(mission.fy / (cam.fy * scale) - 1) <= tolerance:
            return []
    ref = map_cameras[0]
    return [
        f"the mission camera ({mission.width}x{mission.height}, fx {mission.fx:.1f}, fy {mission.fy:.1f}) "
        f"differs from the map's ({ref.width}x{ref.height}, fx {ref.fx:.1f}, fy {ref.fy:.1f}): if both "
        "recordings come from one camera, one calibration is wrong (check --calibration / camera_info)"
    ]


def _summed(counts: Sequence[Mapping[str, int]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in counts:
        for k, v in c.items():
            out[k] = out.get(k, 0) + v
    return out


def _unread_results(reports: Sequence[ReadReport], first_index: int) -> list[LocalizationResult]:
    """A failed result, stage ``read``, for each frame a reader dropped whose log_time is
    known (a duplicate stamp is not a frame lost: its twin was read); their frame indices
    follow the read frames' from ``first_index``."""
    out: list[LocalizationResult] = []
    for report in reports:
        for d in report.dropped:
            if d.log_time_ns is None or d.reason == "duplicate header stamp":
                continue
            stamp = d.stamp_ns if d.stamp_ns is not None else d.log_time_ns
            index = first_index + len(out)
            out.append(LocalizationResult(index, stamp, d.log_time_ns, LocalizationStatus.FAILED, 0, 0, "read"))
    return out


def _annotations(
    frames: Sequence[QueryFrame], states: Sequence[FrameState], source: WindowedFeatures
) -> dict[int, FrameAnnotations]:
    return {
        f.index: FrameAnnotations(
            source.features(f.index, 0).keypoints.astype(np.float64),
            st.link_xy if st.localized else None,
            st.link_xyz if st.localized else None,
        )
        for f, st in zip(frames, states, strict=True)
    }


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
