"""Global matching, temporal matching and refinement on a simulated mission, stage by stage."""

from __future__ import annotations

import dataclasses

import pytest

from logproc.geometry import rotation_error_deg, translation_error
from logproc.records import LocalizationStatus
from logproc.stages.query import FrameState


@pytest.fixture(scope="module")
def global_phase(simulated: object, simulated_map: object, test_recipe: object, tmp_path_factory: pytest.TempPathFactory) -> tuple:
    from logproc.io import open_recording
    from logproc.pipeline import Localizer, WindowedFeatures, feature_cache_name, localize_frames

    work = tmp_path_factory.mktemp("stages")
    mission = simulated.mission_path  # type: ignore[attr-defined]
    loc = Localizer.load(simulated_map.map_dir, test_recipe, mission=mission, cache_dir=work, quiet=True)  # type: ignore[arg-type, attr-defined]
    cache = loc.feature_cache(work / feature_cache_name(test_recipe), overwrite=False)  # type: ignore[arg-type]
    with open_recording(mission) as rec:
        phase = localize_frames(loc, rec.frames(), cache, mission=mission, quiet=True)
    source = WindowedFeatures([(cache, q.name) for q in phase.frames])
    gt = {s.stamp_ns: s.parent_from_child for s in simulated.mission_gt}  # type: ignore[attr-defined]
    yield loc, phase, source, gt
    cache.close()


def _accurate(frames: list, states: list[FrameState], gt: dict, indices: list[int]) -> int:
    good = 0
    for i in indices:
        pose = states[i].cam_from_world
        if pose is None or not states[i].localized:
            continue
        est = pose.inverse()
        truth = gt[frames[i].stamp_ns]
        good += translation_error(est, truth) < 0.05 and rotation_error_deg(est, truth) < 1.0
    return good


def test_global_matching_anchors_accurate(global_phase: tuple) -> None:
    _, phase, _, gt = global_phase
    anchors = [i for i, s in enumerate(phase.states) if s.status is LocalizationStatus.ANCHOR]
    assert len(anchors) >= 0.8 * len(phase.states)
    assert _accurate(phase.frames, phase.states, gt, anchors) == len(anchors)
    assert all(s.num_inliers >= 30 for s in phase.states if s.localized)


def test_temporal_and_refine_recover_frames_knocked_out(global_phase: tuple) -> None:
    """Frames whose global result is withheld come back through their neighbours."""
    from logproc.stages.refine import refine
    from logproc.stages.temporal import temporal_match

    loc, phase, source, gt = global_phase
    frames = phase.frames
    knocked = [i for i in range(2, len(frames) - 2, 3) if phase.states[i].localized]
    states = [FrameState(stage="global_match") if i in knocked else dataclasses.replace(s) for i, s in enumerate(phase.states)]
    new = temporal_match(frames, states, source, loc.the_map, loc.matcher, loc.recipe.temporal, loc.recipe.global_match)
    assert new >= 0.8 * len(knocked)
    assert all(states[i].status is LocalizationStatus.TEMPORAL for i in knocked if states[i].localized)
    assert _accurate(frames, states, gt, knocked) >= 0.8 * len(knocked)

    # Refinement with a strict temporal step out of the way: knock the same frames out again.
    strict = dataclasses.replace(loc.recipe.global_match, min_inliers=10_000)
    states = [FrameState(stage="temporal") if i in knocked else s for i, s in enumerate(states)]
    report = refine(frames, states, source, loc.the_map, loc.matcher, loc.recipe.refine, loc.recipe.temporal, strict)
    assert report.registered >= 0.8 * len(knocked)
    assert report.mission_points > 0 and report.bundle_adjusted
    assert all(states[i].status is LocalizationStatus.REFINED for i in knocked if states[i].localized)
    assert _accurate(frames, states, gt, knocked) >= 0.8 * len(knocked)
