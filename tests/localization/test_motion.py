"""Motion checks: where the localized neighbours put a frame."""

from __future__ import annotations

import dataclasses

import numpy as np

from logproc.geometry import Pose, exp_so3
from logproc.localization.motion import (
    conflicting_stretches,
    distance_to_localized,
    expected_position,
    jumps_away,
    outlier_poses,
)
from logproc.localization.state import FrameState
from logproc.records import LocalizationStatus


def _states(centres: list[list[float] | None]) -> list[FrameState]:
    out = []
    for c in centres:
        if c is None:
            out.append(FrameState())
        else:
            world_from_cam = Pose(np.eye(3), np.asarray(c, dtype=np.float64))
            out.append(FrameState(status=LocalizationStatus.ANCHOR, cam_from_world=world_from_cam.inverse()))
    return out


def test_expected_position_interpolates_between_and_extrapolates_beyond() -> None:
    states = _states([[0, 0, 0], [0.1, 0, 0], None, None, [0.4, 0, 0], None])
    centre, step = expected_position(2, states)  # type: ignore[misc]
    np.testing.assert_allclose(centre, [0.2, 0, 0], atol=1e-12)
    assert abs(step - 0.1) < 1e-12
    centre, _ = expected_position(5, states)  # type: ignore[misc]
    np.testing.assert_allclose(centre, [0.5, 0, 0], atol=1e-12)  # from frames 1 and 4
    assert distance_to_localized(3, states) == 1 and distance_to_localized(2, states) == 1
    assert expected_position(0, _states([[0, 0, 0], None])) is None


def test_jumps_away_allows_steps_and_rejects_a_shifted_pose() -> None:
    states = _states([[0, 0, 0], [0.1, 0, 0], None, [0.3, 0, 0]])
    assert not jumps_away(2, states, np.array([0.2, 0.05, 0.0]), 4.0)
    assert jumps_away(2, states, np.array([0.2, 0.5, 0.0]), 4.0)  # 5 steps off
    # Farther from any localized frame, more slack: frame 5 is 2 frames beyond frame 3.
    assert not jumps_away(5, states + _states([None, None]), np.array([0.5, 0.6, 0.0]), 4.0)
    assert not jumps_away(1, _states([[0, 0, 0], None]), np.array([9.0, 9.0, 9.0]), 4.0)  # no prediction


def test_checks_look_only_within_reach() -> None:
    far = _states([[0, 0, 0], [0.1, 0, 0]] + [None] * 10 + [[1.2, 0, 0], [1.3, 0, 0]])
    assert expected_position(7, far, reach=4) is None  # nothing localized within 4 frames
    centre, _ = expected_position(7, far, reach=20)  # type: ignore[misc]
    np.testing.assert_allclose(centre, [0.7, 0, 0], atol=1e-12)
    assert distance_to_localized(7, far) == 5


def _anchors(n: int, *, turn_deg_per_frame: float = 0.0) -> list[FrameState]:
    """n anchors 0.1 apart along x, turning about z by ``turn_deg_per_frame``, each linked
    to a ground point 2 below it."""
    out = []
    for i in range(n):
        world_from_cam = Pose(exp_so3(np.array([0.0, 0.0, np.radians(turn_deg_per_frame * i)])), np.array([0.1 * i, 0.0, 2.0]))
        out.append(FrameState(status=LocalizationStatus.ANCHOR, cam_from_world=world_from_cam.inverse(),
                              link_xyz=np.array([[0.1 * i, 0.0, 0.0]])))
    return out


def _replaced(states: list[FrameState], i: int, world_from_cam: Pose) -> list[FrameState]:
    out = list(states)
    out[i] = FrameState(status=LocalizationStatus.ANCHOR, cam_from_world=world_from_cam.inverse(), link_xyz=states[i].link_xyz)
    return out


def test_an_anchor_turned_or_shifted_against_its_neighbours_is_an_outlier() -> None:
    states = _anchors(12)
    assert outlier_poses(states, 5) == []
    assert outlier_poses(_anchors(12, turn_deg_per_frame=6.0), 5) == []  # a steady turn is motion
    here = states[6].cam_from_world.inverse()  # type: ignore[union-attr]
    turned = Pose(here.rotation @ exp_so3(np.array([0.0, 0.0, np.pi])), here.translation)
    assert outlier_poses(_replaced(states, 6, turned), 5) == [6]  # the tile grid's 180 deg copy
    shifted = Pose(here.rotation, here.translation + np.array([0.0, 1.5, 0.0]))
    assert outlier_poses(_replaced(states, 6, shifted), 5) == [6]  # 15 steps off
    nudged = Pose(here.rotation, here.translation + np.array([0.0, 0.08, 0.0]))
    assert outlier_poses(_replaced(states, 6, nudged), 5) == []  # within a step or so
    # off the line between its neighbours by more than a step + 0.1 x the 2 m to its points
    aside = Pose(here.rotation, here.translation + np.array([0.0, 0.35, 0.0]))
    assert outlier_poses(_replaced(states, 6, aside), 5) == [6]
    gapped = _replaced(states, 6, aside)
    gapped[5] = FrameState()  # a failed frame between: interpolated over two frames
    assert outlier_poses(gapped, 5) == [6]
    tilted = Pose(here.rotation @ exp_so3(np.array([np.radians(20.0), 0.0, 0.0])), here.translation)
    assert outlier_poses(_replaced(states, 6, tilted), 5) == [6]  # 20 deg off a path that does not turn
    # only anchors are judged (and count as neighbours) with anchors_only
    tracked = _replaced(states, 6, turned)
    tracked[6] = dataclasses.replace(tracked[6], status=LocalizationStatus.TEMPORAL)
    assert outlier_poses(tracked, 5, anchors_only=True) == [] and outlier_poses(tracked, 5) == [6]


def test_anchors_without_a_consensus_are_kept() -> None:
    states = _anchors(3)
    here = states[1].cam_from_world.inverse()  # type: ignore[union-attr]
    assert outlier_poses(states[:2], 5) == []  # too few to judge
    # every neighbour disagrees with every other: nobody to side with
    scattered = _anchors(3)
    for i, dy in ((0, 3.0), (2, -3.0)):
        p = scattered[i].cam_from_world.inverse()  # type: ignore[union-attr]
        scattered = _replaced(scattered, i, Pose(p.rotation, p.translation + np.array([0.0, dy, 0.0])))
    assert outlier_poses(scattered, 5) == []
    # failed frames and far anchors are not neighbours
    sparse = [*_anchors(2), FrameState(), FrameState(), *_anchors(1)]
    far = Pose(here.rotation, here.translation + np.array([0.0, 5.0, 0.0]))
    assert outlier_poses(_replaced(sparse, 4, far), 2) == []


def _path(centres_xy: list[tuple[float, float]], headings_deg: list[float]) -> list[FrameState]:
    out = []
    for (x, y), h in zip(centres_xy, headings_deg, strict=True):
        world_from_cam = Pose(exp_so3(np.array([0.0, 0.0, np.radians(h)])), np.array([x, y, 2.0]))
        out.append(FrameState(status=LocalizationStatus.ANCHOR, cam_from_world=world_from_cam.inverse(), link_xyz=np.array([[x, y, 0.0]])))
    return out


def test_missions_without_smooth_motion_or_with_a_speeding_turn_lose_nothing() -> None:
    # key frames in pairs: a small step, then a jump to another view (an orbit sampled sparsely)
    xy, heading = [], []
    for p in range(9):
        for q in range(2):
            xy.append((0.9 * p + 0.08 * q, 0.3 * (p % 2)))
            heading.append(40.0 * p + q)
    assert outlier_poses(_path(xy, heading), 10) == []
    # a turn that speeds up from 3 to 15 deg per frame and slows down again
    rates = [3.0 + 12.0 * np.sin(np.pi * k / 20) for k in range(21)]
    assert outlier_poses(_path([(0.1 * k, 0.0) for k in range(21)], list(np.cumsum(rates))), 10) == []


def test_short_wrong_runs_are_outliers_long_ones_are_not() -> None:
    states = _anchors(20)

    def turned(states: list[FrameState], run: range) -> list[FrameState]:
        for i in run:
            here = states[i].cam_from_world.inverse()  # type: ignore[union-attr]
            states = _replaced(states, i, Pose(here.rotation @ exp_so3(np.array([0.0, 0.0, np.pi])), here.translation))
        return states

    assert outlier_poses(turned(states, range(8, 11)), 10) == [8, 9, 10]  # three in the middle
    assert outlier_poses(turned(states, range(0, 3)), 10) == [0, 1, 2]  # at the start, before a long chain
    assert outlier_poses(turned(states, range(17, 20)), 10) == [17, 18, 19]  # at the end
    assert outlier_poses(turned(states, range(6, 12)), 10) == []  # six in a row: more than max_run
    assert outlier_poses(turned(states, range(6, 12)), 10, max_run=6) == list(range(6, 12))


def test_poses_without_links_get_the_slack_of_their_neighbours_depth() -> None:
    """The plane stage's poses have no 2D-3D links: a track that bends aside while the
    heading holds (a lane change) leaves them off the straight line between their neighbours
    by more than a step, which the ground's distance around them allows; a copy placed a
    metre aside still goes."""
    bend = [0.4 * np.sin(np.pi * (i - 6) / 6) if 6 <= i <= 12 else 0.0 for i in range(20)]
    states = _path([(0.1 * i, y) for i, y in enumerate(bend)], [0.0] * 20)
    unlinked = [dataclasses.replace(s, link_xyz=np.zeros((0, 3))) if 6 <= i <= 13 else s for i, s in enumerate(states)]
    assert outlier_poses(states, 10) == []
    assert outlier_poses(unlinked, 10) == []  # 0.1 x the 2 m the linked neighbours see
    assert outlier_poses(_shifted(unlinked, range(8, 12), 1.0), 10) == [8, 9, 10, 11]
    # nothing linked within reach: no slack to borrow
    bare = [dataclasses.replace(s, link_xyz=np.zeros((0, 3))) for s in states]
    assert outlier_poses(bare, 10) != []


def _shifted(states: list[FrameState], run: range, dy: float) -> list[FrameState]:
    for i in run:
        here = states[i].cam_from_world.inverse()  # type: ignore[union-attr]
        states = _replaced(states, i, Pose(here.rotation, here.translation + np.array([0.0, dy, 0.0])))
    return states


def _inliers(states: list[FrameState], run: range, count: int) -> list[FrameState]:
    return [dataclasses.replace(s, num_inliers=count) if i in run else s for i, s in enumerate(states)]


def test_of_two_contradicting_stretches_the_one_with_fewer_anchor_inliers_goes() -> None:
    # 13 frames, then 16 placed 1.5 m aside (15 steps): a repeated patch of the floor
    states = _shifted(_anchors(29), range(13, 29), 1.5)
    assert outlier_poses(states, 10) == []  # too long for a short-run check
    assert conflicting_stretches(_inliers(states, range(0, 13), 200), 10) == list(range(13, 29))
    assert conflicting_stretches(_inliers(states, range(13, 29), 200), 10) == list(range(0, 13))
    # only anchors count: the same inliers on borrowed links give the stretch nothing
    borrowed = [dataclasses.replace(s, status=LocalizationStatus.REFINED) if i < 13 else s for i, s in enumerate(
        _inliers(states, range(0, 13), 200))]
    assert conflicting_stretches(_inliers(borrowed, range(13, 29), 10), 10) == list(range(0, 13))
    assert conflicting_stretches(states, 10) == list(range(29))  # no evidence either way: both go
    # a failed frame at the break changes nothing; a consistent mission loses nothing
    gapped = list(states)
    gapped[13] = FrameState()
    assert conflicting_stretches(_inliers(gapped, range(0, 13), 200), 10) == list(range(14, 29))
    assert conflicting_stretches(_anchors(29), 10) == []


def test_a_stretch_the_poses_beyond_it_contradict_goes_whatever_its_inliers() -> None:
    states = _inliers(_shifted(_anchors(30), range(10, 18), 1.5), range(10, 18), 500)
    assert conflicting_stretches(states, 10) == list(range(10, 18))


def test_stretches_too_short_too_far_apart_or_without_smooth_motion_are_kept() -> None:
    states = _inliers(_anchors(29), range(0, 13), 200)
    assert conflicting_stretches(_shifted(states, range(26, 29), 1.5), 10) == []  # 3 frames: outlier_poses' to judge
    far = _shifted(states, range(13, 29), 1.5)
    for i in range(8, 20):
        far[i] = FrameState()
    assert conflicting_stretches(far, 10) == []  # 12 frames apart: beyond reach
    # key frames in pairs, a small step then a jump to another view: nothing moves smoothly
    xy = [(0.9 * p + 0.08 * q, 0.0) for p in range(12) for q in range(2)]
    assert conflicting_stretches(_path(xy, [0.0] * len(xy)), 10) == []


def test_a_turn_that_speeds_up_briefly_is_one_stretch_and_a_wrong_stretch_beside_it_still_goes() -> None:
    # pool_survey's turn: 4 deg per frame, up to 15 deg for one frame: its step turns more than
    # the median turn within reach (4) + 10 deg, the steps on both sides of it almost as fast
    rates = [{19: 9.0, 20: 13.0, 21: 15.0, 22: 13.0, 23: 9.0}.get(k, 4.0) for k in range(40)]
    headings = list(np.cumsum(rates))
    path = _path([(0.1 * k, 0.0) for k in range(40)], headings)
    assert conflicting_stretches(path, 10) == []
    assert outlier_poses(path, 10) == []
    # frames 30-37 turned by 180 deg (a tile grid's copy) after the turn: still contradicted
    wrong = _inliers(_path([(0.1 * k, 0.0) for k in range(40)],
                           [h + (180.0 if 30 <= k < 38 else 0.0) for k, h in enumerate(headings)]), range(30), 200)
    assert conflicting_stretches(wrong, 10) == list(range(30, 38))


def test_every_contradiction_along_a_long_mission_is_settled() -> None:
    # 40 stretches of 6 frames, every other one 1.5 m aside with fewer inliers: each aside one goes
    aside = [i for i in range(240) if (i // 6) % 2 == 1]
    states = _inliers(_anchors(240), range(240), 100)
    for i in aside:
        states = _inliers(_shifted(states, range(i, i + 1), 1.5), range(i, i + 1), 10)
    assert conflicting_stretches(states, 10) == aside
