"""The covariance of a PnP pose: calibrated on synthetic links with known pixel noise, and
carried through the output MCAP."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from logproc.geometry import Camera, Pose, exp_so3, log_so3
from logproc.localization.pose_estimation import (
    COVARIANCE_CALIBRATION,
    Correspondences,
    estimate_pose,
    pose_covariance,
)

CAMERA = Camera(640, 480, 500.0, 500.0, 319.5, 239.5)


def test_95_percent_of_errors_fall_inside_the_95_percent_ellipsoid() -> None:
    rng = np.random.default_rng(0)
    world_from_cam = Pose(exp_so3(np.array([0.1, -0.2, 0.05])), np.array([0.3, -0.1, -2.0]))
    inside, trials = 0, 200
    for _ in range(trials):
        cam_pts = np.column_stack([rng.uniform(-1.5, 1.5, 150), rng.uniform(-1, 1, 150), rng.uniform(3, 6, 150)])
        xyz = world_from_cam.transform(cam_pts)
        uv, _ = CAMERA.project(world_from_cam.inverse(), xyz)
        noisy = uv + rng.normal(0.0, 1.0, uv.shape)
        corr = Correspondences(np.arange(len(xyz)), noisy, xyz, np.arange(len(xyz)))
        est = estimate_pose(corr, CAMERA, max_error_px=6.0, seed=1)
        assert est is not None
        # exact map points: the Gauss-Newton covariance alone (no calibration for map errors)
        cov = pose_covariance(CAMERA, est.cam_from_world, noisy, xyz, calibration=1.0)
        assert cov is not None and cov.shape == (6, 6)
        calibrated = pose_covariance(CAMERA, est.cam_from_world, noisy, xyz)
        assert calibrated is not None and np.allclose(calibrated, COVARIANCE_CALIBRATION * cov)
        got = est.world_from_cam
        err = np.concatenate([got.translation - world_from_cam.translation,
                              log_so3(got.rotation @ world_from_cam.rotation.T)])
        inside += float(err @ np.linalg.solve(cov, err)) <= 12.592  # chi-square, 6 dof, 95 %
    # near 95 %: a little under, since the pose is pycolmap's robust (Cauchy) refinement,
    # a little less efficient than the least squares the covariance is of
    assert 0.85 <= inside / trials <= 0.99


def test_too_few_links_give_no_covariance() -> None:
    xyz = np.array([[0.0, 0.0, 5.0], [1.0, 0.0, 5.0], [0.0, 1.0, 5.0], [1.0, 1.0, 6.0], [0.5, 0.2, 4.0], [0.3, 0.9, 5.5]])
    uv, _ = CAMERA.project(Pose.identity(), xyz)
    assert pose_covariance(CAMERA, Pose.identity(), uv, xyz) is None


def test_covariance_reaches_the_output(tmp_path: Path) -> None:
    from logproc.io import open_recording, read_results, write_results
    from logproc.records import LocalizationResult, LocalizationStatus

    cov = np.diag([1e-4, 2e-4, 3e-4, 1e-5, 2e-5, 3e-5]).reshape(-1)
    results = [
        LocalizationResult(0, 10, 10, LocalizationStatus.ANCHOR, 90, 100, "global_match",
                           Pose.identity(), covariance=tuple(cov.tolist())),
        LocalizationResult(1, 20, 20, LocalizationStatus.ANCHOR, 90, 100, "plane", Pose.identity()),
        LocalizationResult(2, 30, 30, LocalizationStatus.FAILED, 0, 0, "global_match"),
    ]
    out = tmp_path / "out.mcap"
    write_results(out, results)
    back = read_results(out)
    assert back[0].covariance is not None and np.allclose(back[0].covariance, cov)
    assert back[1].covariance is None and back[2].covariance is None
    with open_recording(out) as rec:
        msgs = [m for m in rec.raw_messages(["/logproc/camera_pose_covariance"])]
        assert len(msgs) == 1
        decoded = rec.typestore_for(msgs[0].channel).deserialize_cdr(msgs[0].data, msgs[0].channel.msgtype)
    assert np.allclose(decoded.pose.covariance, cov)
