"""Global matching, temporal matching and refinement on a simulated mission, stage by stage."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from logproc.geometry import Pose, exp_so3, rotation_error_deg, translation_error
from logproc.localization.state import FrameState
from logproc.records import LocalizationStatus


@pytest.fixture(scope="module")
def raw_global_phase(simulated: object, simulated_map: object, test_recipe: object, tmp_path_factory: pytest.TempPathFactory) -> tuple:
    from logproc.io import open_recording
    from logproc.localization.localizer import Localizer, feature_cache_name
    from logproc.localization.mission_features import WindowedFeatures
    from logproc.localization.run import global_phase

    work = tmp_path_factory.mktemp("stages")
    mission = simulated.mission_path  # type: ignore[attr-defined]
    loc = Localizer.load(simulated_map.map_dir, test_recipe, mission=mission, cache_dir=work, quiet=True)  # type: ignore[arg-type, attr-defined]
    cache = loc.feature_cache(work / feature_cache_name(test_recipe), overwrite=False)  # type: ignore[arg-type]
    with open_recording(mission) as rec:
        phase = global_phase(loc, rec.frames(), cache, mission=mission, quiet=True)
    source = WindowedFeatures([(cache, q.name) for q in phase.frames])
    gt = {s.stamp_ns: s.parent_from_child for s in simulated.mission_gt}  # type: ignore[attr-defined]
    yield loc, phase, source, gt
    cache.close()


@pytest.fixture(scope="module")
def global_phase(raw_global_phase: tuple) -> tuple:
    """The global phase as the whole-mission stages get it: after the anchor consensus."""
    from logproc.localization.run import drop_outliers

    loc, phase, source, gt = raw_global_phase
    states = [dataclasses.replace(s) for s in phase.states]
    drop_outliers(states, loc.recipe.consensus, anchors_only=True)
    return loc, dataclasses.replace(phase, states=states), source, gt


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


def test_global_matching_anchors_accurate(raw_global_phase: tuple) -> None:
    """Every anchor the consensus keeps is accurate, and it drops only inaccurate ones (a
    turned copy of a frame can anchor it at a turned pose: this texture repeats when turned)."""
    from logproc.localization.run import drop_outliers

    loc, phase, _, gt = raw_global_phase
    states = [dataclasses.replace(s) for s in phase.states]
    dropped = drop_outliers(states, loc.recipe.consensus, anchors_only=True)
    assert _accurate(phase.frames, phase.states, gt, dropped) == 0
    anchors = [i for i, s in enumerate(states) if s.status is LocalizationStatus.ANCHOR]
    assert len(anchors) >= 0.8 * len(phase.states)
    assert _accurate(phase.frames, states, gt, anchors) == len(anchors)
    assert all(s.num_inliers >= 30 for s in phase.states if s.localized)


def test_temporal_and_refine_recover_frames_knocked_out(global_phase: tuple) -> None:
    """Frames whose global result is withheld come back through their neighbours."""
    from logproc.localization.refine import refine
    from logproc.localization.temporal import temporal_match

    loc, phase, source, gt = global_phase
    frames = phase.frames
    knocked = [i for i in range(2, len(frames) - 2, 3) if phase.states[i].localized]
    states = [FrameState(stage="global_match") if i in knocked else dataclasses.replace(s) for i, s in enumerate(phase.states)]
    new = temporal_match(frames, states, source, loc.the_map, loc.matcher, loc.recipe.temporal, loc.recipe.global_match)
    assert new >= 0.8 * len(knocked)
    assert all(states[i].status is LocalizationStatus.TEMPORAL for i in knocked if states[i].localized)
    assert _accurate(frames, states, gt, knocked) >= 0.8 * len(knocked)

    # A pose away from where the neighbours' motion puts it is not taken (aliasing on
    # repetitive ground gives such consistent but shifted registrations): move every other
    # frame 2 m sideways, so the knocked frames' true poses look like jumps.
    shift = Pose(np.eye(3), np.array([2.0, 0.0, 0.0]))
    moved = [
        FrameState(stage="global_match") if i in knocked
        else dataclasses.replace(s, cam_from_world=s.cam_from_world @ shift.inverse()) if s.localized and s.cam_from_world
        else dataclasses.replace(s)
        for i, s in enumerate(phase.states)
    ]
    assert temporal_match(frames, moved, source, loc.the_map, loc.matcher, loc.recipe.temporal, loc.recipe.global_match) == 0

    # Refinement with a strict temporal step out of the way: knock the same frames out again.
    strict = dataclasses.replace(loc.recipe.global_match, min_inliers=10_000)
    states = [FrameState(stage="temporal") if i in knocked else s for i, s in enumerate(states)]
    report = refine(frames, states, source, loc.the_map, loc.matcher, loc.recipe.refine, loc.recipe.temporal, strict)
    assert report.registered >= 0.8 * len(knocked)
    assert report.mission_points > 0 and report.bundle_adjusted
    assert all(states[i].status is LocalizationStatus.REFINED for i in knocked if states[i].localized)
    assert _accurate(frames, states, gt, knocked) >= 0.8 * len(knocked)


def test_covisibility_clusters_group_frames_that_share_points() -> None:
    from types import SimpleNamespace

    import numpy as np

    from logproc.localization.global_match import covisibility_clusters

    # frames 0-1-2 chained by shared points, 3 alone, 4 shares too few points with 3
    point_index = [
        np.array([0, 1, 2, 3, 4, 5, -1]),
        np.array([3, 4, 5, 6, 7, 8, 9]),
        np.array([6, 7, 8, 9, 10, -1, -1]),
        np.array([20, 21, 22, 23, 24, 25]),
        np.array([24, 25, 30, 31, 32, 33]),
    ]
    fake_map = SimpleNamespace(point_index=point_index)
    clusters = covisibility_clusters([2, 0, 3, 1, 4], fake_map, min_shared=3)  # type: ignore[arg-type]
    assert sorted(sorted(c) for c in clusters) == [[0, 1, 2], [3], [4]]


def test_global_matching_with_covisibility_clustering_stays_accurate(global_phase: tuple) -> None:
    import dataclasses as dc

    from logproc.localization.global_match import global_match

    loc, phase, source, gt = global_phase
    config = dc.replace(loc.recipe.global_match, covisibility_clustering=True)
    anchors = []
    states = []
    for q, state in zip(phase.frames, phase.states, strict=True):
        if not state.localized:
            states.append(state)
            continue
        scores = {0: (np.asarray(sorted(state.map_support)), np.ones(len(state.map_support), np.float32))}
        states.append(global_match(q, source, scores, loc.the_map, loc.matcher, config))
        anchors.append(q.index)
    assert sum(states[i].status is LocalizationStatus.ANCHOR for i in anchors) >= 0.9 * len(anchors)
    good = [i for i in anchors if states[i].status is LocalizationStatus.ANCHOR]
    assert _accurate(phase.frames, states, gt, good) == len(good)


class _Counting:
    """A matcher that counts the pairs it is asked to match."""

    def __init__(self, matcher: object) -> None:
        self.matcher, self.pairs = matcher, 0

    def match_many(self, query: object, others: list) -> list:
        self.pairs += len(others)
        return self.matcher.match_many(query, others)  # type: ignore[attr-defined, no-any-return]


def test_global_matching_gives_up_on_frames_with_too_few_links(global_phase: tuple) -> None:
    from logproc.localization.global_match import global_match

    loc, phase, source, _ = global_phase
    q, state = next((q, s) for q, s in zip(phase.frames, phase.states, strict=True) if s.localized)
    support = sorted(state.map_support, key=lambda j: -state.map_support[j])
    others = [j for j in range(len(loc.the_map.frames)) if j not in state.map_support]
    retrieved = np.asarray((support + others)[:4])
    scores = {0: (retrieved, np.ones(len(retrieved), np.float32))}
    hurried = dataclasses.replace(loc.recipe.global_match, match_batch=2, early_stop_inliers=0)
    counting = _Counting(loc.matcher)
    assert global_match(q, source, scores, loc.the_map, counting, hurried).localized  # type: ignore[arg-type]
    assert counting.pairs == 4
    hopeless = dataclasses.replace(hurried, min_links_per_frame=10_000.0)
    counting = _Counting(loc.matcher)
    given_up = global_match(q, source, scores, loc.the_map, counting, hopeless)  # type: ignore[arg-type]
    assert not given_up.localized and given_up.num_matches > 0
    assert counting.pairs == 2  # the first batch only


def test_prior_map_frames_are_matched_first_and_stop_early(global_phase: tuple) -> None:
    from logproc.localization.global_match import global_match
    from logproc.localization.run import _prior_frames

    loc, phase, source, _ = global_phase
    i = next(i for i in range(1, len(phase.states)) if phase.states[i - 1].localized and phase.states[i].localized)
    before = phase.states[i - 1]
    prior = _prior_frames(phase.states[:i], 2)
    assert prior == sorted(before.map_support, key=lambda j: (-before.map_support[j], j))[:2]
    assert _prior_frames(phase.states[:i], 0) == [] and _prior_frames([FrameState()], 2) == []
    # retrieval ranks the prior frames last: with them first, one pair is enough
    others = [j for j in range(len(loc.the_map.frames)) if j not in prior]
    retrieved = np.asarray(others[:4] + prior)
    scores = {0: (retrieved, np.ones(len(retrieved), np.float32))}
    config = dataclasses.replace(loc.recipe.global_match, match_batch=1, early_stop_inliers=30, min_links_per_frame=0.0)
    counting = _Counting(loc.matcher)
    state = global_match(phase.frames[i], source, scores, loc.the_map, counting, config, prior=prior)  # type: ignore[arg-type]
    assert state.localized and counting.pairs == 1
    assert max(state.map_support, key=lambda j: state.map_support[j]) == prior[0]


def test_matching_only_the_triangulated_map_keypoints_keeps_the_links(global_phase: tuple) -> None:
    from logproc.localization.global_match import match_map_frames

    loc, phase, source, _ = global_phase
    q, state = next((q, s) for q, s in zip(phase.frames, phase.states, strict=True) if s.localized)
    j = max(state.map_support, key=lambda k: state.map_support[k])
    subset, index = loc.the_map.triangulated(j)
    assert len(subset) == int(np.sum(loc.the_map.point_index[j] >= 0)) < len(loc.the_map.features[j])
    assert np.array_equal(subset.keypoints, loc.the_map.features[j].keypoints[index])
    query = source.features(q.index, 0)
    full, _ = match_map_frames(query, loc.the_map, [j], loc.matcher)
    tri, src = match_map_frames(query, loc.the_map, [j], loc.matcher, triangulated_only=True)
    assert len(tri) >= 0.7 * len(full) and set(src.tolist()) == {j}
    # each link's point is the one the map frame's matched keypoint sees
    assert np.array_equal(tri.points_xyz, loc.the_map.points_xyz[tri.point_ids])
    assert set(tri.point_ids.tolist()) <= set(loc.the_map.point_index[j][index].tolist())


def test_mission_points_only_where_lent_and_matched_once(global_phase: tuple) -> None:
    """Refinement triangulates only around the frames that lend links, and a second round
    reuses the first round's matches."""
    from logproc.localization.refine import triangulate_mission_points

    loc, phase, source, _ = global_phase
    Counting = lambda: _Counting(loc.matcher)  # noqa: E731

    def fresh() -> list[FrameState]:
        return [dataclasses.replace(s) for s in phase.states]

    everywhere, counting = Counting(), Counting()
    all_points = triangulate_mission_points(phase.frames, fresh(), source, everywhere)  # type: ignore[arg-type]
    lender = next(i for i, s in enumerate(phase.states) if s.localized)
    cache: dict = {}
    states = fresh()
    some = triangulate_mission_points(phase.frames, states, source, counting, touching={lender}, cache=cache)  # type: ignore[arg-type]
    assert 0 < some < all_points
    assert 0 < counting.pairs <= 6 < everywhere.pairs  # pairs up to 3 apart on either side
    assert len(states[lender].link_keypoint) > len(phase.states[lender].link_keypoint)
    before = counting.pairs
    again = triangulate_mission_points(phase.frames, fresh(), source, counting, touching={lender}, cache=cache)  # type: ignore[arg-type]
    assert again == some and counting.pairs == before


def test_weak_anchor_is_reinforced_by_its_window(global_phase: tuple) -> None:
    """An anchor left with few links and a pose 8 cm off gets the links its neighbours lend
    and comes back; strong anchors are left alone."""
    from logproc.localization.temporal import reinforce_anchors

    loc, phase, source, gt = global_phase
    frames = phase.frames
    weak = next(i for i in range(2, len(frames) - 2) if phase.states[i].localized and phase.states[i - 1].localized)
    states = [dataclasses.replace(s) for s in phase.states]
    s = states[weak]
    off = Pose(np.eye(3), np.array([0.08, 0.0, 0.0]))
    keep = slice(0, 12)
    states[weak] = dataclasses.replace(
        s,
        cam_from_world=s.cam_from_world @ off.inverse(),  # type: ignore[operator]
        num_inliers=12,
        link_keypoint=s.link_keypoint[keep], link_point=s.link_point[keep],
        link_xyz=s.link_xyz[keep], link_xy=s.link_xy[keep],
    )
    assert _accurate(frames, states, gt, [weak]) == 0
    config = dataclasses.replace(loc.recipe.temporal, reinforce_below=13)
    changed = reinforce_anchors(frames, states, source, loc.the_map, loc.matcher, config, loc.recipe.global_match)
    assert changed == 1  # only the weak one is below 13 inliers
    assert states[weak].status is LocalizationStatus.ANCHOR and states[weak].num_inliers > 12
    assert _accurate(frames, states, gt, [weak]) == 1
    untouched = [i for i in range(len(frames)) if i != weak]
    assert all(states[i].cam_from_world is phase.states[i].cam_from_world for i in untouched)


def test_borrowed_links_do_not_outvote_an_anchors_own(global_phase: tuple) -> None:
    """An anchor whose own links all agree on a pose 0.5 m away from what its neighbours lend
    keeps its pose: a re-estimate that drops its own links as outliers never replaces it."""
    from logproc.localization.temporal import reinforce_anchors

    loc, phase, source, _gt = global_phase
    frames = phase.frames
    i = next(k for k in range(2, len(frames) - 2) if phase.states[k].localized and phase.states[k - 1].localized)
    states = [dataclasses.replace(s) for s in phase.states]
    s = states[i]
    shift = np.array([0.5, 0.0, 0.0])
    keep = slice(0, 12)
    # Own links moved with the pose: self-consistent, and 0.5 m from what the window sees.
    states[i] = dataclasses.replace(
        s,
        cam_from_world=s.cam_from_world @ Pose(np.eye(3), -shift),  # type: ignore[operator]
        num_inliers=12,
        link_keypoint=s.link_keypoint[keep], link_point=s.link_point[keep],
        link_xyz=s.link_xyz[keep] + shift, link_xy=s.link_xy[keep],
    )
    before = states[i].cam_from_world
    config = dataclasses.replace(loc.recipe.temporal, reinforce_below=13)
    changed = reinforce_anchors(frames, states, source, loc.the_map, loc.matcher, config, loc.recipe.global_match)
    assert changed == 0 and states[i].cam_from_world is before
    replaced = reinforce_anchors(frames, states, source, loc.the_map, loc.matcher, config, loc.recipe.global_match, min_own_kept=0.0)
    assert replaced == 1  # without the guard the borrowed links win


def test_consensus_drops_a_turned_anchor_and_temporal_matching_puts_it_back(global_phase: tuple) -> None:
    """The simulated mission's anchors the consensus kept agree (none dropped again); one given the
    pose of a copy turned by 180 deg about its optical axis is dropped (failed, stage
    consensus), and the temporal step localizes it again where it is."""
    from logproc.localization.config import ConsensusConfig
    from logproc.localization.run import drop_outliers
    from logproc.localization.temporal import temporal_match

    loc, phase, source, gt = global_phase
    frames = phase.frames
    config = ConsensusConfig(anchors_reach=10, final_reach=10)
    states = [dataclasses.replace(s) for s in phase.states]
    assert sum(s.status is LocalizationStatus.ANCHOR for s in states) >= 10
    assert drop_outliers(states, config, anchors_only=True) == [] and drop_outliers(states, config, anchors_only=False) == []
    i = next(k for k in range(len(states) // 2, len(states)) if states[k].status is LocalizationStatus.ANCHOR)
    flip = Pose(np.diag([-1.0, -1.0, 1.0]), np.zeros(3))
    states[i] = dataclasses.replace(states[i], cam_from_world=flip @ states[i].cam_from_world)  # type: ignore[operator]
    assert drop_outliers(states, config, anchors_only=True) == [i]
    assert states[i].stage == "consensus" and not states[i].localized
    temporal_match(frames, states, source, loc.the_map, loc.matcher, loc.recipe.temporal, loc.recipe.global_match)
    assert _accurate(frames, states, gt, [i]) == 1


UP_Z = np.array([0.0, 0.0, 1.0])


def test_a_leaning_anchor_is_dropped_and_temporal_matching_puts_it_back(global_phase: tuple) -> None:
    """On the simulated mission with an IMU that agrees with the true poses, no anchor is dropped;
    one anchor given a pose pitched 20° about its camera centre is (failed, stage gravity), and
    the temporal step localizes it again where it is."""
    from logproc.localization.plane.ground import GroundPlane
    from logproc.localization.run import drop_tilted
    from logproc.localization.temporal import temporal_match

    loc, phase, source, gt = global_phase
    frames = phase.frames
    ground = GroundPlane(np.zeros(3), UP_Z, np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), 0.9, 1.0)
    judging = dataclasses.replace(loc, ground=ground, recipe=dataclasses.replace(loc.recipe, imu=dataclasses.replace(loc.recipe.imu, max_tilt_deg=10.0)))
    ups = [gt[q.stamp_ns].rotation.T @ UP_Z for q in frames]
    states = [dataclasses.replace(s) for s in phase.states]
    assert drop_tilted(judging, states, ups, UP_Z, anchors_only=True) == []
    i = next(k for k in range(len(states) // 2, len(states)) if states[k].status is LocalizationStatus.ANCHOR)
    world_from_cam = states[i].cam_from_world.inverse()  # type: ignore[union-attr]
    pitch = exp_so3(np.radians(20.0) * np.array([1.0, 0.0, 0.0]))
    states[i] = dataclasses.replace(states[i], cam_from_world=Pose(world_from_cam.rotation @ pitch, world_from_cam.translation).inverse())
    assert drop_tilted(judging, states, ups, UP_Z, anchors_only=True) == [i]
    assert states[i].stage == "gravity" and not states[i].localized
    temporal_match(frames, states, source, loc.the_map, loc.matcher, loc.recipe.temporal, loc.recipe.global_match)
    est = states[i].cam_from_world
    assert est is not None
    truth = gt[frames[i].stamp_ns]
    assert translation_error(est.inverse(), truth) < 0.05 and rotation_error_deg(est.inverse(), truth) < 1.0


def test_a_shifted_stretch_of_the_simulated_mission_is_dropped_and_nothing_else(global_phase: tuple) -> None:
    """The simulated mission's poses give no contradicting stretches; its second half moved
    1 m aside, with its anchors' inliers cut below the first half's, is dropped (failed, stage
    consensus)."""
    from logproc.localization.config import ConsensusConfig
    from logproc.localization.run import drop_stretches

    _loc, phase, _source, _gt = global_phase
    config = ConsensusConfig(final_reach=10, stretches=True)
    states = [dataclasses.replace(s) for s in phase.states]
    localized = [i for i, s in enumerate(states) if s.localized]
    assert len(localized) >= 12
    assert drop_stretches(states, config) == []
    half = localized[len(localized) // 2 :]
    aside = Pose(np.eye(3), np.array([1.0, 0.0, 0.0]))
    for i in half:  # the camera centre moved 1 m along the world x axis
        moved = aside @ states[i].cam_from_world.inverse()  # type: ignore[union-attr]
        states[i] = dataclasses.replace(states[i], cam_from_world=moved.inverse(), num_inliers=1)
    assert drop_stretches(states, config) == half
    assert all(states[i].stage == "consensus" and not states[i].localized for i in half)
    assert all(states[i].localized for i in localized if i not in half)
