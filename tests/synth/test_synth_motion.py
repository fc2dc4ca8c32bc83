"""Trajectories are smooth and cover the site; the IMU integrates back to the trajectory."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline

from logproc.errors import SynthError
from logproc.geometry import log_so3, rotation_angle_deg
from logproc.synth import ImuNoise, SynthPlan, ideal_imu, integrate_imu, simulate_imu
from logproc.synth.trajectory import PassPlan, Trajectory, Wobble, path_trajectory


def test_frames_move_smoothly_at_the_planned_speed(small_plan: SynthPlan) -> None:
    cfg = small_plan.config
    step = cfg.speed_mps / cfg.rate_hz
    for traj, times in ((small_plan.map_traj, small_plan.map_times_s), (small_plan.mission_traj, small_plan.mission_times_s)):
        pos = traj.positions_xyz(times)
        steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
        assert steps.max() < 1.1 * step  # no teleports
        assert steps.min() > 0.4 * step  # slows in turns, never stops
        dense = np.linspace(0, times[-1], 2000)
        acc = np.linalg.norm(traj.accelerations_xyz(dense), axis=1)
        assert acc.max() < 8.0  # m/s^2: a vehicle, not a jump


def test_mission_differs_from_the_survey(small_plan: SynthPlan) -> None:
    cfg = small_plan.config
    map_pos = small_plan.map_traj.positions_xyz(small_plan.map_times_s)
    mis_pos = small_plan.mission_traj.positions_xyz(small_plan.mission_times_s)
    assert np.median(mis_pos[:, 2]) - np.median(map_pos[:, 2]) == pytest.approx(
        cfg.mission_altitude_m - cfg.map_altitude_m, abs=0.1
    )
    # Headings: the camera's image-up direction (-y axis) in the horizontal plane.
    def heading_deg(traj: Trajectory, t: np.ndarray) -> np.ndarray:
        up = -traj.world_from_cam_rotations(t)[:, :, 1]
        return np.degrees(np.arctan2(up[:, 1], up[:, 0]))

    delta = np.median(heading_deg(small_plan.mission_traj, small_plan.mission_times_s)) - np.median(
        heading_deg(small_plan.map_traj, small_plan.map_times_s)
    )
    assert delta == pytest.approx(cfg.mission_heading_deg, abs=5.0)
    # The mission stays over the surveyed block (its centres within the survey's xy hull + 0.5 m).
    lo, hi = map_pos[:, :2].min(axis=0) - 0.5, map_pos[:, :2].max(axis=0) + 0.5
    assert ((mis_pos[:, :2] >= lo) & (mis_pos[:, :2] <= hi)).all()
    # ... and flies across the lanes (its direction of travel along y somewhere).
    vel = small_plan.mission_traj.velocities_xyz(small_plan.mission_times_s)
    assert (np.abs(vel[:, 1]) > 0.8 * np.linalg.norm(vel[:, :2], axis=1)).any()


def test_gyro_is_the_derivative_of_the_attitude(small_plan: SynthPlan) -> None:
    traj = small_plan.mission_traj
    h = 1e-5
    for t in (0.3, 1.7, 3.1):
        r0 = traj.world_from_cam_rotations(t - h)[0]
        r1 = traj.world_from_cam_rotations(t + h)[0]
        np.testing.assert_allclose(traj.angular_velocities_cam(t)[0], log_so3(r0.T @ r1) / (2 * h), atol=1e-7)


def _window(plan: SynthPlan, t0: float, seconds: float) -> np.ndarray:
    rate = plan.config.imu_rate_hz
    return t0 + np.arange(round(seconds * rate) + 1) / rate


def test_ideal_imu_integrates_back_to_the_trajectory(small_plan: SynthPlan) -> None:
    traj = small_plan.mission_traj
    t = _window(small_plan, 0.5, 1.0)
    gyro, accel = ideal_imu(traj, t)
    rots, pos, _ = integrate_imu(
        t, gyro, accel, traj.world_from_cam_rotations(t[0])[0], traj.positions_xyz(t[0])[0], traj.velocities_xyz(t[0])[0]
    )
    assert np.linalg.norm(pos[-1] - traj.positions_xyz(t[-1])[0]) < 1e-3
    assert rotation_angle_deg(rots[-1].T @ traj.world_from_cam_rotations(t[-1])[0]) < 0.01


def test_noisy_imu_drifts_within_its_noise_budget(small_plan: SynthPlan) -> None:
    traj = small_plan.mission_traj
    t = _window(small_plan, 0.5, 1.0)
    data = simulate_imu(traj, t, ImuNoise(), np.random.default_rng(0))
    # Known biases removed, the white noise alone: ~mm and ~0.01 deg over a second.
    rots, pos, _ = integrate_imu(
        t, data.gyro - data.gyro_bias, data.accel - data.accel_bias,
        traj.world_from_cam_rotations(t[0])[0], traj.positions_xyz(t[0])[0], traj.velocities_xyz(t[0])[0],
    )
    assert np.linalg.norm(pos[-1] - traj.positions_xyz(t[-1])[0]) < 0.01
    assert rotation_angle_deg(rots[-1].T @ traj.world_from_cam_rotations(t[-1])[0]) < 0.1
    # With the biases left in, the error grows (the biases are really there).
    _, pos_b, _ = integrate_imu(
        t, data.gyro, data.accel,
        traj.world_from_cam_rotations(t[0])[0], traj.positions_xyz(t[0])[0], traj.velocities_xyz(t[0])[0],
    )
    assert np.linalg.norm(data.accel_bias) > 0
    assert np.linalg.norm(pos_b[-1] - pos[-1]) > 1e-4


def test_accelerometer_reads_gravity_at_rest_in_the_optical_frame() -> None:
    still = BSpline(np.arange(-3.0, 5.0), np.tile([1.0, 2.0, 2.0], (4, 1)), 3)  # constant position
    traj = Trajectory(still, 1.0, Wobble(np.radians(30.0)), Wobble(0.0), Wobble(0.0), 0.0)
    gyro, accel = ideal_imu(traj, np.array([0.5]))
    np.testing.assert_allclose(accel[0], [0.0, 0.0, -9.81], atol=1e-9)  # z forward = down
    np.testing.assert_allclose(gyro[0], 0.0, atol=1e-12)
    # Tilted 90 deg forward (looking ahead): the upward specific force is along -y (y is down).
    ahead = Trajectory(still, 1.0, Wobble(0.0), Wobble(0.0), Wobble(0.0), np.pi / 2)
    np.testing.assert_allclose(ideal_imu(ahead, np.array([0.5]))[1][0], [0.0, -9.81, 0.0], atol=1e-9)


def test_too_slow_a_pass_is_refused() -> None:
    plan = PassPlan(altitude_m=2.0, speed_mps=1e-9, heading_deg=0.0, tilt_deg=0.0)
    with pytest.raises(SynthError, match="speed"):
        path_trajectory(np.array([[0.0, 0.0], [1.0, 0.0]]), 1.0, plan, np.random.default_rng(0))


def test_imu_samples_line_up_with_camera_frames(small_plan: SynthPlan) -> None:
    imu = small_plan.imu_times_s
    assert small_plan.config.imu_rate_hz >= 100
    for t in small_plan.mission_times_s:
        assert np.min(np.abs(imu - t)) < 1e-9
    assert imu[0] == 0.0 and imu[-1] == pytest.approx(small_plan.mission_times_s[-1])


def test_a_longer_mission_loops_over_the_same_survey(small_plan: SynthPlan) -> None:
    import dataclasses

    from logproc.synth.plan import plan_simulation

    cfg = small_plan.config
    long = plan_simulation(dataclasses.replace(cfg, mission_frames=4 * cfg.frames))
    assert len(long.mission_times_s) == 4 * cfg.frames and len(long.map_times_s) == cfg.frames
    np.testing.assert_allclose(long.map_traj.positions_xyz(long.map_times_s), small_plan.map_traj.positions_xyz(small_plan.map_times_s))
    assert long.imu_times_s[-1] == pytest.approx(long.mission_times_s[-1])
    assert len(dataclasses.replace(cfg, mission_frames=4 * cfg.frames).mission_strengths()) == 4 * cfg.frames
    # four times as long over the same block: within the survey's xy hull + 0.5 m, as the short one
    map_pos = long.map_traj.positions_xyz(long.map_times_s)
    mis_pos = long.mission_traj.positions_xyz(long.mission_times_s)
    lo, hi = map_pos[:, :2].min(axis=0) - 0.5, map_pos[:, :2].max(axis=0) + 0.5
    assert ((mis_pos[:, :2] >= lo) & (mis_pos[:, :2] <= hi)).all()
    # no mission_frames: the config (and so its digest) reads as before the option existed
    assert "mission_frames" not in cfg.as_dict() and long.config.as_dict()["mission_frames"] == 4 * cfg.frames
