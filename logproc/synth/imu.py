"""A strapdown IMU at the camera, from a :class:`~logproc.synth.trajectory.Trajectory`.

Measured in the camera optical frame (what the recordings' ``/imu/data`` frame ``camera``
means): gyroscope = body rates, accelerometer = specific force ``R^T (a - g)`` with
``g = (0, 0, -9.81)`` in the z-up world, so a camera at rest looking down reads
``(0, 0, -9.81)``. Noise is white per sample, biases are constant per recording (seeded).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from logproc.geometry import exp_so3
from logproc.synth.scene import F64
from logproc.synth.trajectory import Trajectory

GRAVITY_M_S2 = 9.81
GRAVITY_WORLD = np.array([0.0, 0.0, -GRAVITY_M_S2])


@dataclass(frozen=True)
class ImuNoise:
    """Per-sample white noise (std) and the std of the constant biases drawn per recording."""

    gyro_noise_rad_s: float = 0.0017
    accel_noise_m_s2: float = 0.02
    gyro_bias_rad_s: float = 0.002
    accel_bias_m_s2: float = 0.03

    @staticmethod
    def none() -> ImuNoise:
        return ImuNoise(0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ImuData:
    """Samples of one recording: times (N,) s from the trajectory start, gyro and accel (N, 3)."""

    times_s: F64
    gyro: F64
    accel: F64
    gyro_bias: F64
    accel_bias: F64


def ideal_imu(traj: Trajectory, times_s: F64) -> tuple[F64, F64]:
    """Noise-free gyro (N, 3) and accelerometer (N, 3) in the camera frame."""
    t = np.asarray(times_s, dtype=np.float64)
    rot = traj.world_from_cam_rotations(t)
    force_world = traj.accelerations_xyz(t) - GRAVITY_WORLD
    accel = np.einsum("nji,nj->ni", rot, force_world)
    return traj.angular_velocities_cam(t), accel


def simulate_imu(
    traj: Trajectory, times_s: F64, noise: ImuNoise, rng: np.random.Generator
) -> ImuData:
    """Measured samples: ideal + constant bias + white noise."""
    t = np.asarray(times_s, dtype=np.float64)
    gyro, accel = ideal_imu(traj, t)
    gyro_bias = rng.normal(0.0, noise.gyro_bias_rad_s, 3)
    accel_bias = rng.normal(0.0, noise.accel_bias_m_s2, 3)
    gyro = gyro + gyro_bias + rng.normal(0.0, noise.gyro_noise_rad_s, gyro.shape)
    accel = accel + accel_bias + rng.normal(0.0, noise.accel_noise_m_s2, accel.shape)
    return ImuData(t, gyro, accel, gyro_bias, accel_bias)


def integrate_imu(
    times_s: F64,
    gyro: F64,
    accel: F64,
    rotation0: F64,
    position0: F64,
    velocity0: F64,
) -> tuple[F64, F64, F64]:
    """Dead-reckon from an initial world_from_cam rotation (3, 3), position and velocity (3,).

    Trapezoidal rates and forces between samples. Returns rotations (N, 3, 3), positions and
    velocities (N, 3) at the sample times.
    """
    n = len(times_s)
    rots = np.empty((n, 3, 3))
    pos = np.empty((n, 3))
    vel = np.empty((n, 3))
    rots[0], pos[0], vel[0] = rotation0, position0, velocity0
    for k in range(n - 1):
        dt = float(times_s[k + 1] - times_s[k])
        r_next = rots[k] @ exp_so3(0.5 * (gyro[k] + gyro[k + 1]) * dt)
        a0 = rots[k] @ accel[k] + GRAVITY_WORLD
        a1 = r_next @ accel[k + 1] + GRAVITY_WORLD
        rots[k + 1] = r_next
        vel[k + 1] = vel[k] + 0.5 * (a0 + a1) * dt
        pos[k + 1] = pos[k] + vel[k] * dt + (a0 / 3.0 + a1 / 6.0) * dt * dt
    return rots, pos, vel
