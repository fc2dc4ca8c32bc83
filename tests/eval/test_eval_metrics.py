"""The paper's metrics, APE / RPE and the status breakdown on synthetic trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest
from eval_helpers import T0, make_gt, make_results, poses_of

from logproc.errors import EvalError
from logproc.eval.associate import associate
from logproc.eval.metrics import (
    EvalConfig,
    Threshold,
    evaluate,
    frame_statuses,
    looks_inverted,
    rotation_errors_deg,
)
from logproc.eval.trajectory import Trajectory
from logproc.geometry import Pose, exp_so3, rotation_angle_deg

TH = (Threshold(0.1, 5.0), Threshold(0.5, 15.0))


def _shifted(gt: Trajectory, offset: np.ndarray) -> Trajectory:
    return Trajectory(gt.stamps_ns, gt.positions_xyz + offset, gt.rotations)


def test_exact_estimate_scores_100_percent_and_zero_error(gt: Trajectory) -> None:
    res = evaluate(gt, gt, EvalConfig(thresholds=TH))
    assert res.recall == (1.0, 1.0)
    assert res.n_matched == len(gt) == 40
    assert res.translation.max == 0.0
    assert res.rotation.max < 1e-6
    assert res.ape.translation_part.rmse == 0.0
    assert res.ape.rotation_angle_deg.max < 1e-6
    assert res.rpe.n_pairs == 39
    assert res.rpe.translation_part.max < 1e-12
    assert res.rpe.rotation_part.max < 1e-9


def test_translation_perturbation_gives_the_expected_error(gt: Trajectory) -> None:
    res = evaluate(gt, _shifted(gt, np.array([0.03, 0.04, 0.0])), EvalConfig(thresholds=TH))
    np.testing.assert_allclose(res.translation_errors_m, 0.05, atol=1e-12)
    assert res.translation.median == pytest.approx(0.05)
    assert res.translation.std == pytest.approx(0.0, abs=1e-12)
    assert res.recall == (1.0, 1.0)
    # Just over the bound: nothing is within it.
    tight = evaluate(gt, _shifted(gt, np.array([0.03, 0.04, 0.0])),
                     EvalConfig(thresholds=(Threshold(0.049, 5.0),)))
    assert tight.recall == (0.0,)
    # A constant world offset leaves the relative motion intact: RPE 0, APE 0.05.
    assert res.ape.translation_part.mean == pytest.approx(0.05)
    assert res.rpe.translation_part.max < 1e-9


def test_rotation_perturbation_gives_the_expected_angle(gt: Trajectory) -> None:
    delta = exp_so3(np.radians(7.0) * np.array([1.0, 2.0, 2.0]) / 3.0)
    est = Trajectory(gt.stamps_ns, gt.positions_xyz, gt.rotations @ delta)
    res = evaluate(gt, est, EvalConfig(thresholds=TH))
    np.testing.assert_allclose(res.rotation_errors_deg, 7.0, atol=1e-9)
    assert res.recall == (0.0, 1.0)  # 7° > 5°, < 15°
    assert res.ape.rotation_angle_deg.mean == pytest.approx(7.0)
    # evo's rotation part: ||R - I||_F = 2 sqrt(2) sin(θ/2).
    expected = 2 * math.sqrt(2) * math.sin(math.radians(7.0) / 2)
    assert res.ape.rotation_part.mean == pytest.approx(expected)


def test_mixed_per_frame_errors_give_mean_std_median(gt: Trajectory) -> None:
    offsets = np.zeros((len(gt), 3))
    offsets[:, 0] = np.linspace(0.0, 0.39, len(gt))  # 0.00, 0.01, ... 0.39 m
    est = Trajectory(gt.stamps_ns, gt.positions_xyz + offsets, gt.rotations)
    res = evaluate(gt, est, EvalConfig(thresholds=(Threshold(0.095, 5.0), Threshold(0.5, 15.0))))
    assert res.recall[0] == pytest.approx(10 / 40)  # 0.00 .. 0.09
    assert res.recall[1] == 1.0
    assert res.translation.mean == pytest.approx(np.mean(offsets[:, 0]))
    assert res.translation.std == pytest.approx(np.std(offsets[:, 0]))
    assert res.translation.median == pytest.approx(0.195)


def test_dropped_frames_lower_recall_by_their_share(gt: Trajectory) -> None:
    keep = [i for i in range(len(gt)) if i % 5 != 2]  # drop 8 of 40
    res = evaluate(gt, gt.subset(keep), EvalConfig(thresholds=TH))
    assert res.n_matched == 32
    assert res.recall == pytest.approx((0.8, 0.8))
    assert np.isnan(res.translation_errors_m[2])
    # Errors are over the localized frames only: still zero.
    assert res.translation.n == 32 and res.translation.max == 0.0


def test_no_estimate_at_all_scores_zero(gt: Trajectory) -> None:
    res = evaluate(gt, Trajectory.empty(), EvalConfig(thresholds=TH))
    assert res.recall == (0.0, 0.0)
    assert res.translation.n == 0 and math.isnan(res.translation.median)


def test_world_from_cam_cam_from_world_mixup_scores_near_zero(gt: Trajectory) -> None:
    inverted = Trajectory.from_poses(gt.stamps_ns.tolist(), [p.inverse() for p in poses_of(gt)])
    res = evaluate(gt, inverted, EvalConfig(thresholds=TH))
    assert max(res.recall) < 0.1
    assert res.translation.median > 1.0
    # ... and diagnosed: read the other way round, the estimate is exact.
    assert looks_inverted(gt, inverted, res)
    assert not looks_inverted(gt, gt, evaluate(gt, gt, EvalConfig(thresholds=TH)))
    np.testing.assert_allclose(inverted.inverted().positions_xyz, gt.positions_xyz, atol=1e-12)


def test_quaternion_and_its_negation_give_the_same_error() -> None:
    q = np.array([0.1, -0.4, 0.3, 0.85])
    a = Pose.from_quat_xyzw(q, [0, 0, 0])
    b = Pose.from_quat_xyzw(-q, [0, 0, 0])
    ref = Pose.from_quat_xyzw([0.0, 0.2, 0.1, 0.97], [0, 0, 0])
    errs = rotation_errors_deg(np.stack([ref.rotation] * 2), np.stack([a.rotation, b.rotation]))
    assert errs[0] == pytest.approx(errs[1], abs=1e-9)
    assert errs[0] == pytest.approx(rotation_angle_deg(ref.rotation.T @ a.rotation), abs=1e-6)
    assert rotation_errors_deg(a.rotation[None], b.rotation[None])[0] < 1e-6


@pytest.mark.parametrize("angle_deg", [1e-5, 0.01, 1.0, 45.0, 89.0, 91.0, 135.0, 179.9, 180.0])
def test_rotation_error_is_precise_over_the_whole_range(angle_deg: float) -> None:
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    base = exp_so3(np.array([0.2, 0.1, -0.3]))
    other = base @ exp_so3(np.radians(angle_deg) * axis)
    err = rotation_errors_deg(base[None], other[None])[0]
    assert err == pytest.approx(angle_deg, rel=1e-6, abs=1e-9)


def test_se3_alignment_removes_a_rigid_frame_change(gt: Trajectory) -> None:
    rot = exp_so3(np.array([0.1, -0.2, 0.7]))
    moved = Trajectory(gt.stamps_ns, gt.positions_xyz, gt.rotations).transformed(
        rot, np.array([1.0, -2.0, 0.5])
    )
    raw = evaluate(gt, moved, EvalConfig(thresholds=TH))
    assert raw.recall == (0.0, 0.0)
    aligned = evaluate(gt, moved, EvalConfig(thresholds=TH, align="se3"))
    assert aligned.recall == (1.0, 1.0)
    assert aligned.ape.translation_part.max < 1e-9
    assert aligned.ape.rotation_angle_deg.max < 1e-5
    np.testing.assert_allclose(aligned.alignment.rotation, rot.T, atol=1e-9)


def test_sim3_alignment_recovers_the_scale(gt: Trajectory) -> None:
    rot = exp_so3(np.array([0.0, 0.0, 1.2]))
    moved = gt.transformed(rot, np.array([0.3, 0.1, 0.0]), scale=2.5)
    se3 = evaluate(gt, moved, EvalConfig(thresholds=TH, align="se3"))
    assert se3.ape.translation_part.rmse > 0.5
    sim3 = evaluate(gt, moved, EvalConfig(thresholds=TH, align="sim3"))
    assert sim3.alignment.scale == pytest.approx(1 / 2.5)
    assert sim3.ape.translation_part.max < 1e-9
    assert sim3.recall == (1.0, 1.0)


def test_alignment_needs_three_poses(gt: Trajectory) -> None:
    with pytest.raises(EvalError, match="at least 3"):
        evaluate(gt, gt.subset([0, 1]), EvalConfig(align="se3"))


def test_rpe_of_one_displaced_frame(gt: Trajectory) -> None:
    positions = gt.positions_xyz.copy()
    positions[10] += np.array([0.0, 0.0, 0.3])
    res = evaluate(gt, Trajectory(gt.stamps_ns, positions, gt.rotations), EvalConfig(thresholds=TH))
    # Pairs (9, 10) and (10, 11) see the 0.3 m jump; every other pair is exact.
    assert res.rpe.translation_part.max == pytest.approx(0.3)
    assert res.rpe.translation_part.sse == pytest.approx(2 * 0.09)
    assert res.recall == pytest.approx((39 / 40, 1.0))


def test_status_breakdown(gt: Trajectory) -> None:
    results = make_results(gt)
    est = Trajectory.from_results(results)
    res = evaluate(gt, est, EvalConfig(thresholds=TH), results=results)
    groups = {g.status: g for g in res.by_status or ()}
    assert [g.status for g in res.by_status or ()] == ["anchor", "temporal", "refined", "failed"]
    assert groups["anchor"].n == 16 and groups["anchor"].recall == (1.0, 1.0)
    assert groups["temporal"].n == 8 and groups["temporal"].recall == (0.0, 1.0)
    assert groups["temporal"].translation_median_m == pytest.approx(0.2)
    assert groups["refined"].recall == (1.0, 1.0)
    assert groups["failed"].n == 8 and groups["failed"].n_with_pose == 0
    assert groups["failed"].recall == (0.0, 0.0)
    assert res.recall == pytest.approx((24 / 40, 32 / 40))
    for k in range(2):
        assert sum(g.within_of_all[k] for g in groups.values()) == pytest.approx(res.recall[k])


def test_missing_results_are_their_own_group(gt: Trajectory) -> None:
    results = make_results(gt)[:30]
    statuses = frame_statuses(gt, results, EvalConfig())
    assert statuses[29] == "failed" and statuses[30:] == ("missing",) * 10


def test_association_tolerance_offset_and_one_to_one() -> None:
    gt = np.array([0, 100_000_000, 200_000_000], dtype=np.int64) + T0
    within = associate(gt, gt + 500_000)  # 0.5 ms late: kept with the 1 ms default
    assert within.num_matched == 3 and np.all(within.dt_ns == 500_000)
    late = associate(gt, gt + 2_000_000)
    assert late.num_matched == 0
    shifted = associate(gt, gt - 5_000_000_000, t_offset_ns=5_000_000_000)
    assert shifted.num_matched == 3
    # One estimate between two GT frames serves the nearer one only.
    one = associate(gt, np.array([T0 + 50_000_000 + 1], dtype=np.int64), t_max_diff_ns=60_000_000)
    assert one.est_index.tolist() == [-1, 0, -1]
    with pytest.raises(EvalError):
        associate(gt, gt, t_max_diff_ns=-1)


def test_duplicate_estimates_count_once(gt: Trajectory) -> None:
    doubled = Trajectory.from_poses(
        gt.stamps_ns.tolist() * 2, poses_of(gt) + poses_of(make_gt(seed=5))
    )
    res = evaluate(gt, doubled, EvalConfig(thresholds=TH))
    assert res.n_matched == 40 and res.recall[1] == 1.0
    # The stable sort puts the first copy (the exact one) first.
    assert res.translation.max == 0.0


def test_bad_thresholds_and_config() -> None:
    with pytest.raises(EvalError):
        Threshold(0.0, 5.0)
    with pytest.raises(EvalError):
        EvalConfig(thresholds=())
    with pytest.raises(EvalError):
        evaluate(Trajectory.empty(), make_gt())
