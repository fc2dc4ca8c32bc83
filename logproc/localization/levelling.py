"""Poses levelled by the IMU's gravity. A camera over ground far below trades tilt against
position: its links leave roll and pitch loose where the IMU's up does not. Each pose, a
Gaussian with the covariance of the links it was estimated from, is fused with the IMU's up
as a prior on its tilt."""

from __future__ import annotations

from collections.abc import Container, Sequence
from dataclasses import dataclass

import numpy as np

from logproc.geometry import FloatArray, Pose
from logproc.localization.config import ImuCheckConfig
from logproc.localization.imu import ImuAtFrames
from logproc.localization.imu_checks import anchors_up
from logproc.localization.pose_estimation import pose_moved
from logproc.localization.state import FrameState

#: standard gravity (m/s^2): about the length of the IMU's mean specific force
_G = 9.80665


@dataclass(frozen=True)
class Gravity:
    """What levels poses: the IMU's up at each frame ``ups_cam`` (3,, camera axes; None: not
    known there), the world's up ``world_up`` (3,) and the prior's ``sigma_deg``."""

    ups_cam: Sequence[FloatArray | None]
    world_up: FloatArray
    sigma_deg: float

    def up_at(self, i: int) -> FloatArray | None:
        return self.ups_cam[i] if 0 <= i < len(self.ups_cam) else None


def acceleration_corrected_ups(
    imu: ImuAtFrames,
    ups_cam: Sequence[FloatArray | None],
    stamps_ns: Sequence[int],
    states: Sequence[FrameState],
    *,
    half_s: float = 1.0,
    max_accel: float = 2.0,
) -> list[FloatArray | None]:
    """The IMU's up ``ups_cam[i]`` (3,, camera axes; None stays None) less the vehicle's mean
    acceleration over the window it averages: a turn or a start leaves that in the average
    (~2 deg at 1 m/s around a 3 m turn). The mean acceleration over a window is the change of
    velocity across it over its length, and the localized poses give the velocity at each end
    (a line fitted to the camera centres within ``half_s``, spanning half of it at least). A
    frame not localized, without a velocity at both ends, or with more than ``max_accel``
    (m/s^2; a wrong pose nearby) keeps the IMU's up."""
    out = list(ups_cam)
    posed = [(i, s.cam_from_world) for i, s in enumerate(states) if s.localized and s.cam_from_world is not None]
    if len(posed) < 3:
        return out
    t0 = min(stamps_ns)
    times = np.array([(stamps_ns[i] - t0) * 1e-9 for i, _ in posed])
    order = np.argsort(times, kind="stable")  # a long mission: each window found by bisection
    times = times[order]
    centres = np.stack([p.inverse().translation for _, p in posed])[order]

    def velocity(t: float) -> FloatArray | None:
        lo, hi = np.searchsorted(times, t - half_s, "left"), np.searchsorted(times, t + half_s, "right")
        if hi - lo < 3 or times[hi - 1] - times[lo] < 0.5 * half_s:
            return None
        design = np.c_[np.ones(hi - lo), times[lo:hi] - t]
        coef, *_ = np.linalg.lstsq(design, centres[lo:hi], rcond=None)
        return np.asarray(coef[1], dtype=np.float64)

    for i, pose in posed:
        up = ups_cam[i] if i < len(ups_cam) else None
        first, last = imu.up_window_ns[i]
        if up is None or last <= first:
            continue
        v_first, v_last = velocity((first - t0) * 1e-9), velocity((last - t0) * 1e-9)
        if v_first is None or v_last is None:
            continue
        accel = (v_last - v_first) / ((last - first) * 1e-9)
        if float(np.linalg.norm(accel)) > max_accel:
            continue
        force = _G * np.asarray(up, dtype=np.float64) / np.linalg.norm(up) - pose.rotation @ accel
        out[i] = force / np.linalg.norm(force)
    return out


def level_pose(
    cam_from_world: Pose,
    covariance: FloatArray,
    up_cam: FloatArray,
    world_up: FloatArray,
    sigma_deg: float,
    *,
    iterations: int = 5,
) -> Pose:
    """``cam_from_world`` moved to where its own estimate and the IMU agree best: the pose as
    a Gaussian with ``covariance`` (6, 6) of world_from_cam
    (:func:`~logproc.localization.pose_estimation.pose_covariance`'s order and convention),
    the prior that the world's up ``world_up`` (3,) seen from the camera is the IMU's ``up_cam``
    (3,, camera axes) within ``sigma_deg``. The covariance carries how the links trade tilt
    against position, so levelling the tilt moves the centre as they say (Gauss-Newton on the
    6-vector; a singular covariance: the pose unchanged)."""
    try:
        information = np.linalg.inv(np.asarray(covariance, dtype=np.float64))
    except np.linalg.LinAlgError:
        return cam_from_world
    if not np.all(np.isfinite(information)):
        return cam_from_world
    information = 0.5 * (information + information.T)
    up = np.asarray(up_cam, dtype=np.float64) / np.linalg.norm(up_cam)
    w_up = np.asarray(world_up, dtype=np.float64) / np.linalg.norm(world_up)
    origin = cam_from_world.inverse()
    sigma_rad = np.radians(sigma_deg)

    def moved(delta: FloatArray) -> Pose:  # cam_from_world
        return pose_moved(origin, delta).inverse()

    def tilt(delta: FloatArray) -> FloatArray:
        return np.asarray(np.cross(moved(delta).rotation @ w_up, up) / sigma_rad, dtype=np.float64)

    delta = np.zeros(6)
    eps = 1e-6
    for _ in range(iterations):
        g = tilt(delta)
        jac = np.zeros((3, 6))
        for k in range(3, 6):  # the tilt depends on the rotation only
            d = np.zeros(6)
            d[k] = eps
            jac[:, k] = (tilt(delta + d) - tilt(delta - d)) / (2 * eps)
        hessian = information + jac.T @ jac
        gradient = information @ delta + jac.T @ g
        try:
            step = -np.linalg.solve(hessian, gradient)
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(step)):
            break
        delta = delta + step
        if np.abs(step[3:]).max() < 1e-9:
            break
    return moved(delta)


def level_poses(states: list[FrameState], gravity: Gravity, *, stages: Container[str]) -> list[int]:
    """Every localized frame of a stage in ``stages`` with an IMU up and a covariance, levelled
    in place (:func:`level_pose`; the covariance stays that of its links); their indices."""
    done = []
    for i, state in enumerate(states):
        up = gravity.up_at(i)
        if not state.localized or state.cam_from_world is None or up is None or state.stage not in stages:
            continue
        if state.covariance is None:
            continue
        state.cam_from_world = level_pose(state.cam_from_world, state.covariance, up, gravity.world_up, gravity.sigma_deg)
        done.append(i)
    return done


def levelling_gravity(
    checks: ImuCheckConfig,
    normal_xyz: FloatArray,
    stamps_ns: Sequence[int],
    states: Sequence[FrameState],
    imu: ImuAtFrames,
    ups: Sequence[FloatArray | None],
) -> Gravity | None:
    """What levels the poses: the IMU's ups ``ups`` corrected for the vehicle's accelerations by
    the poses (:func:`acceleration_corrected_ups`) and the map's up the anchors see through them
    (:func:`~logproc.localization.imu_checks.anchors_up` near the ground plane's ``normal_xyz``
    (3,); None: no group agrees on one), with ``checks.level_sigma_deg``."""
    corrected = acceleration_corrected_ups(imu, ups, stamps_ns, states)
    world_up = anchors_up(states, corrected, normal_xyz, checks.max_tilt_deg, checks.max_slope_deg)
    return None if world_up is None else Gravity(corrected, world_up, checks.level_sigma_deg)
