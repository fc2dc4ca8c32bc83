"""Poses levelled by the IMU's up: a prior on tilt, weighed against the pose's covariance."""

from __future__ import annotations

import numpy as np

from logproc.geometry import (
    Camera,
    Pose,
    angle_between_deg,
    exp_so3,
    rotation_error_deg,
    translation_error,
)
from logproc.localization.levelling import (
    Gravity,
    acceleration_corrected_ups,
    level_pose,
    level_poses,
)
from logproc.localization.pose_estimation import Correspondences, estimate_pose, pose_covariance
from logproc.localization.state import FrameState
from logproc.records import LocalizationStatus

CAMERA = Camera(640, 480, 500.0, 500.0, 319.5, 239.5)
Z_UP = np.array([0.0, 0.0, 1.0])


def _over_ground(rng: np.random.Generator) -> Pose:
    """world_from_cam 3 m above the z = 0 ground, looking down and ahead (30 deg from nadir)."""
    down = np.diag([1.0, -1.0, -1.0])
    return Pose(exp_so3(np.array([np.radians(30.0), 0.0, rng.uniform(-np.pi, np.pi)])) @ down, np.r_[rng.uniform(-1, 1, 2), 3.0])


def _ground_links(world_from_cam: Pose, rng: np.random.Generator, n: int, map_noise_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (n, 2) of ground points seen by the camera and the map's points (n, 3) for them,
    each off by ``map_noise_m`` (the map's triangulation error)."""
    cam_from_world = world_from_cam.inverse()
    pts: list[np.ndarray] = []
    while sum(len(p) for p in pts) < n:
        xyz = np.c_[rng.uniform(-8, 8, (4 * n, 2)) + world_from_cam.translation[:2], np.zeros(4 * n)]
        uv, z = CAMERA.project(cam_from_world, xyz)
        ok = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < 640) & (uv[:, 1] >= 0) & (uv[:, 1] < 480)
        pts.append(xyz[ok])
    xyz = np.concatenate(pts)[:n]
    uv, _ = CAMERA.project(cam_from_world, xyz)
    return uv + rng.normal(0.0, 0.5, uv.shape), xyz + rng.normal(0.0, map_noise_m, xyz.shape)


def _pnp(uv: np.ndarray, xyz: np.ndarray) -> tuple[Pose, np.ndarray]:
    """cam_from_world from the links and its covariance."""
    est = estimate_pose(Correspondences(np.arange(len(uv)), uv, xyz, np.arange(len(uv))), CAMERA, max_error_px=50.0)
    assert est is not None
    cov = pose_covariance(CAMERA, est.cam_from_world, uv, xyz)
    assert cov is not None
    return est.cam_from_world, cov


def test_the_imu_up_pulls_loose_poses_towards_the_truth() -> None:
    """Map points 8 cm off (a rough triangulation) leave a PnP pose leaning by a degree or two
    and off by centimetres; fused with the true up as a 1 deg prior, the tilt and the centre are
    both nearer the truth on average, over 30 seeded trials."""
    rng = np.random.default_rng(0)
    tilt_before: list[float] = []
    tilt_after: list[float] = []
    move_before: list[float] = []
    move_after: list[float] = []
    for _ in range(30):
        truth = _over_ground(rng)
        uv, xyz = _ground_links(truth, rng, 80, 0.08)
        pose, cov = _pnp(uv, xyz)
        up_cam = truth.rotation.T @ Z_UP
        levelled = level_pose(pose, cov, up_cam, Z_UP, 1.0)
        for p, tilts, moves in ((pose, tilt_before, move_before), (levelled, tilt_after, move_after)):
            tilts.append(angle_between_deg(p.rotation @ Z_UP, up_cam))
            moves.append(translation_error(p.inverse(), truth))
    assert np.mean(tilt_after) < 0.6 * np.mean(tilt_before)
    assert np.mean(move_after) < 0.9 * np.mean(move_before)


def test_a_pose_the_imu_agrees_with_stays() -> None:
    rng = np.random.default_rng(1)
    truth = _over_ground(rng)
    pose, cov = _pnp(*_ground_links(truth, rng, 60, 0.05))
    levelled = level_pose(pose, cov, pose.rotation @ Z_UP, Z_UP, 1.0)
    assert translation_error(levelled.inverse(), pose.inverse()) < 1e-9
    assert np.allclose(levelled.rotation, pose.rotation, atol=1e-9)


def test_well_linked_poses_follow_their_links_not_a_wrong_up() -> None:
    """An IMU up 3 deg off the truth (a bias) barely moves a pose that 300 exact points fix;
    it moves one that 80 points 8 cm off leave loose."""
    rng = np.random.default_rng(2)
    truth = _over_ground(rng)
    wrong_up = exp_so3(np.radians(3.0) * np.array([1.0, 0.0, 0.0])) @ (truth.rotation.T @ Z_UP)
    firm, firm_cov = _pnp(*_ground_links(truth, rng, 300, 0.0))
    loose, loose_cov = _pnp(*_ground_links(truth, rng, 80, 0.08))
    firm_turn = rotation_error_deg(level_pose(firm, firm_cov, wrong_up, Z_UP, 1.0).inverse(), firm.inverse())
    loose_turn = rotation_error_deg(level_pose(loose, loose_cov, wrong_up, Z_UP, 1.0).inverse(), loose.inverse())
    assert firm_turn < 0.1
    assert loose_turn > 5 * firm_turn


def test_level_poses_touches_the_stages_asked_with_an_up_and_a_covariance_only() -> None:
    rng = np.random.default_rng(3)
    truth = _over_ground(rng)
    _, cov = _pnp(*_ground_links(truth, rng, 60, 0.05))
    tilted = Pose(exp_so3(np.radians(2.0) * np.array([0.0, 1.0, 0.0])) @ truth.rotation, truth.translation).inverse()

    def state(stage: str, covariance: np.ndarray | None = cov) -> FrameState:
        return FrameState(status=LocalizationStatus.ANCHOR, stage=stage, cam_from_world=tilted, num_inliers=60,
                          covariance=covariance)

    states = [state("global_match"), state("plane"), state("global_match", None), state("global_match"), FrameState()]
    up = truth.rotation.T @ Z_UP
    done = level_poses(states, Gravity([up, up, up, None, up], Z_UP, 1.0), stages={"global_match"})
    assert done == [0]
    assert states[0].cam_from_world is not tilted
    assert all(s.cam_from_world is tilted for s in states[1:4])
    levelled = states[0].cam_from_world
    assert levelled is not None and angle_between_deg(levelled.rotation @ Z_UP, up) < 1.5


def test_the_turns_acceleration_is_taken_out_of_the_imu_up() -> None:
    """A camera circling at 1 m/s on a 3 m radius, looking down: the 4 s windows' specific force
    keeps part of the centripetal 0.33 m/s^2 (~1.4 deg of lean); less the velocity change the poses give
    across each window, the up is within 0.3 deg of the truth. A frame not localized keeps the
    IMU's up."""
    from logproc.localization.imu import imu_at_frames
    from logproc.records import ImuSample

    omega, radius = 1.0 / 3.0, 3.0

    def world_from_cam(t: float) -> Pose:
        return Pose(exp_so3(np.array([0.0, 0.0, omega * t])) @ np.diag([1.0, -1.0, -1.0]),
                    np.array([radius * np.cos(omega * t), radius * np.sin(omega * t), 2.0]))

    samples = []
    for k in range(400, 1601):  # 4-16 s at 100 Hz, the frames' span
        t = k * 0.01
        rotation = world_from_cam(t).rotation
        accel = -omega**2 * radius * np.array([np.cos(omega * t), np.sin(omega * t), 0.0])
        samples.append(ImuSample(k * 10_000_000, k * 10_000_000, "imu", rotation.T @ np.array([0.0, 0.0, omega]),
                                 rotation.T @ (accel + 9.80665 * Z_UP)))
    stamps = [int(t * 1e9) for t in np.arange(4.0, 16.01, 0.2)]
    imu = imu_at_frames(stamps, iter(samples))
    truths = [world_from_cam(t * 1e-9) for t in stamps]
    states = [FrameState(status=LocalizationStatus.ANCHOR, stage="global_match", cam_from_world=p.inverse()) for p in truths]
    states[10] = FrameState()
    corrected = acceleration_corrected_ups(imu, imu.up, stamps, states)

    def lean(ups: list, i: int) -> float:
        return angle_between_deg(truths[i].rotation @ ups[i], Z_UP)

    raw = [lean(imu.up, i) for i in range(len(stamps))]
    fixed = [lean(corrected, i) for i in range(len(stamps)) if i != 10]
    assert min(raw) > 1.0
    assert max(fixed) < 0.3
    assert corrected[10] is imu.up[10]
