"""Smooth vehicle trajectories: lawnmower surveys and mission loops, with exact derivatives.

A :class:`Trajectory` is continuous in time ``t`` (seconds from its start): the position is a
uniform cubic B-spline (C2, so accelerations are continuous and the IMU is exact), the
attitude is heading / pitch / roll as a base value plus seeded sinusoids (analytic rates).
The camera sits at the vehicle's origin, tilted forward by ``tilt`` from nadir.

Frames: world ``map`` (x east, y north, z up); body FLU (x forward, y left, z up) with
``world_from_body = Rz(heading) Ry(pitch) Rx(roll)``; camera OpenCV optical (x right,
y down, z forward); at tilt 0 the camera looks straight down with the image top forward.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.interpolate import BSpline

from logproc.errors import SynthError
from logproc.geometry import Pose
from logproc.synth.scene import F64


def body_from_cam(tilt_rad: float) -> F64:
    """Rotation (3, 3) of the camera optical frame in the body frame, tilted forward."""
    c, s = np.cos(tilt_rad), np.sin(tilt_rad)
    x_cam = [0.0, -1.0, 0.0]  # image right = body right
    y_cam = [-c, 0.0, -s]  # image down = backward (nadir) ... down (forward-looking)
    z_cam = [s, 0.0, -c]  # optical axis: down, tilted toward forward
    return np.array([x_cam, y_cam, z_cam]).T


@dataclass(frozen=True)
class Wobble:
    """``base + sum_k amp_k sin(freq_k t + phase_k)`` (rad, rad/s): a smooth seeded signal."""

    base: float
    amp: tuple[float, ...] = ()
    freq: tuple[float, ...] = ()
    phase: tuple[float, ...] = ()

    @staticmethod
    def random(base: float, amplitude: float, rng: np.random.Generator, periods_s: tuple[float, float] = (4.0, 15.0)) -> Wobble:
        """Three sinusoids of total amplitude ~``amplitude`` with periods in ``periods_s``."""
        k = 3
        amps = tuple(float(a) for a in amplitude * rng.dirichlet(np.ones(k)))
        freqs = tuple(float(2 * np.pi / p) for p in rng.uniform(*periods_s, size=k))
        phases = tuple(float(p) for p in rng.uniform(0, 2 * np.pi, size=k))
        return Wobble(base, amps, freqs, phases)

    def value(self, t: F64) -> F64:
        out = np.full_like(t, self.base, dtype=np.float64)
        for a, f, p in zip(self.amp, self.freq, self.phase, strict=True):
            out = out + a * np.sin(f * t + p)
        return out

    def rate(self, t: F64) -> F64:
        out = np.zeros_like(t, dtype=np.float64)
        for a, f, p in zip(self.amp, self.freq, self.phase, strict=True):
            out = out + a * f * np.cos(f * t + p)
        return out

    def as_dict(self) -> dict[str, Any]:
        return {"base": self.base, "amp": list(self.amp), "freq": list(self.freq), "phase": list(self.phase)}


def _rz(a: F64) -> F64:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _ry(a: F64) -> F64:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _rx(a: F64) -> F64:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


@dataclass(frozen=True)
class Trajectory:
    """Camera motion over ``[0, duration_s]``: position B-spline + attitude wobbles + tilt."""

    spline: Any  # scipy BSpline t -> (3,)
    duration_s: float
    heading: Wobble
    pitch: Wobble
    roll: Wobble
    tilt_rad: float
    info: dict[str, Any] = field(default_factory=dict)

    def _t(self, t: F64 | float) -> F64:
        return np.atleast_1d(np.asarray(t, dtype=np.float64))

    def positions_xyz(self, t: F64 | float) -> F64:
        """Camera centres (N, 3) at times t (N,)."""
        return np.asarray(self.spline(self._t(t)), dtype=np.float64)

    def velocities_xyz(self, t: F64 | float) -> F64:
        """World velocities (N, 3)."""
        return np.asarray(self.spline.derivative(1)(self._t(t)), dtype=np.float64)

    def accelerations_xyz(self, t: F64 | float) -> F64:
        """World accelerations (N, 3) (gravity not included)."""
        return np.asarray(self.spline.derivative(2)(self._t(t)), dtype=np.float64)

    def world_from_body_rotations(self, t: F64 | float) -> F64:
        tt = self._t(t)
        return np.asarray(
            _rz(self.heading.value(tt)) @ _ry(self.pitch.value(tt)) @ _rx(self.roll.value(tt)),
            dtype=np.float64,
        )

    def world_from_cam_rotations(self, t: F64 | float) -> F64:
        """Camera orientations (N, 3, 3), camera-to-world."""
        return self.world_from_body_rotations(t) @ body_from_cam(self.tilt_rad)

    def angular_velocities_cam(self, t: F64 | float) -> F64:
        """Body rates (N, 3) in the camera frame (what a gyro at the camera measures), rad/s.

        ZYX Euler rates to body rates: w_b = (r' - y' sin p, p' cos r + y' sin r cos p,
        -p' sin r + y' cos r cos p) for heading y, pitch p, roll r.
        """
        tt = self._t(t)
        yaw_d, pitch_d, roll_d = self.heading.rate(tt), self.pitch.rate(tt), self.roll.rate(tt)
        p, r = self.pitch.value(tt), self.roll.value(tt)
        w_body = np.stack(
            [
                roll_d - yaw_d * np.sin(p),
                pitch_d * np.cos(r) + yaw_d * np.sin(r) * np.cos(p),
                -pitch_d * np.sin(r) + yaw_d * np.cos(r) * np.cos(p),
            ],
            axis=1,
        )
        return np.asarray(w_body @ body_from_cam(self.tilt_rad), dtype=np.float64)

    def pose(self, t: float) -> Pose:
        """``world_from_cam`` at time t (s)."""
        return Pose(self.world_from_cam_rotations(t)[0], self.positions_xyz(t)[0])

    def poses(self, t: F64) -> list[Pose]:
        rots = self.world_from_cam_rotations(t)
        pos = self.positions_xyz(t)
        return [Pose(r, p) for r, p in zip(rots, pos, strict=True)]


@dataclass(frozen=True)
class PassPlan:
    """How a vehicle flies one pass: altitude above z = 0, speed, heading held, camera tilt,
    and the amplitudes of its wobbles (heading, pitch/roll in degrees, altitude in metres)."""

    altitude_m: float
    speed_mps: float
    heading_deg: float
    tilt_deg: float
    heading_wobble_deg: float = 2.0
    attitude_wobble_deg: float = 1.5
    altitude_wobble_m: float = 0.05

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


def resample_polyline(points: F64, spacing: float) -> F64:
    """Points (M, D) at equal arc-length ``spacing`` along a polyline (N, D)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(int(np.floor(s[-1] / spacing)), 1)
    q = np.linspace(0.0, n * spacing, n + 1)
    return np.stack([np.interp(q, s, points[:, k]) for k in range(points.shape[1])], axis=1)


def polyline_length(points: F64) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def lawnmower_waypoints(n_lanes: int, lane_length: float, spacing: float) -> F64:
    """Waypoints (2 n_lanes, 2) of lanes along x, centred on the origin, alternating direction."""
    ys = (np.arange(n_lanes) - (n_lanes - 1) / 2.0) * spacing
    pts = []
    for k, y in enumerate(ys):
        xa, xb = -lane_length / 2.0, lane_length / 2.0
        if k % 2:
            xa, xb = xb, xa
        pts += [(xa, y), (xb, y)]
    return np.asarray(pts, dtype=np.float64)


def loop_waypoints(half_x: float, half_y: float, start_corner: int = 0, laps: int = 3) -> F64:
    """A rectangle loop (crossing legs along y, parallel legs along x), repeated ``laps`` times."""
    corners = np.array([(-half_x, -half_y), (-half_x, half_y), (half_x, half_y), (half_x, -half_y)])
    corners = np.roll(corners, -start_corner, axis=0)
    return np.asarray(np.concatenate([np.tile(corners, (laps, 1)), corners[:1]]), dtype=np.float64)


def path_trajectory(
    waypoints_xy: F64,
    duration_s: float,
    plan: PassPlan,
    rng: np.random.Generator,
    *,
    control_period_s: float = 0.5,
) -> Trajectory:
    """Fly ``waypoints_xy`` (M, 2) at ``plan.speed_mps`` for ``duration_s``; corners round off.

    Control points are laid on the polyline every ``speed * control_period_s`` metres (the
    last leg is extended if the path is short), so the uniform B-spline keeps the speed on
    straight legs and slows a little in turns, like a vehicle.
    """
    if duration_s <= 0 or plan.speed_mps < 0.01:
        raise SynthError(
            f"a pass needs a positive duration and a speed of at least 0.01 m/s, got "
            f"{duration_s:g} s at {plan.speed_mps:g} m/s"
        )
    spacing = plan.speed_mps * control_period_s
    pts = np.asarray(waypoints_xy, dtype=np.float64)
    need = plan.speed_mps * (duration_s + 4 * control_period_s) + 2 * spacing
    have = polyline_length(pts)
    if have < need:
        direction = pts[-1] - pts[-2]
        direction = direction / np.linalg.norm(direction)
        pts = np.vstack([pts, pts[-1] + direction * (need - have)])
    # Lead-in: one control spacing before the first waypoint, so t = 0 sits on the path.
    lead = pts[0] - (pts[1] - pts[0]) / np.linalg.norm(pts[1] - pts[0]) * spacing
    ctrl_xy = resample_polyline(np.vstack([lead, pts]), spacing)
    s = np.arange(len(ctrl_xy), dtype=np.float64) * spacing
    alt = Wobble.random(plan.altitude_m, plan.altitude_wobble_m, rng, (6.0, 20.0))
    ctrl_z = alt.value(s / plan.speed_mps)
    ctrl = np.column_stack([ctrl_xy, ctrl_z])
    n = len(ctrl)
    knots = (np.arange(n + 4) - 3.0) * control_period_s
    # Domain of a uniform cubic B-spline: [knots[3], knots[n]]; shift so t = 0 is its start.
    # Extrapolation only serves motion blur a few ms before the start (cubic continuation).
    spline = BSpline(knots, ctrl, 3, extrapolate=True)
    domain = knots[n] - knots[3]
    if domain < duration_s:
        raise SynthError("internal: trajectory shorter than the pass")
    head = np.radians(plan.heading_deg)
    wob = np.radians(plan.attitude_wobble_deg)
    return Trajectory(
        spline=spline,
        duration_s=float(duration_s),
        heading=Wobble.random(head, np.radians(plan.heading_wobble_deg), rng),
        pitch=Wobble.random(0.0, wob, rng, (3.0, 9.0)),
        roll=Wobble.random(0.0, wob, rng, (3.0, 9.0)),
        tilt_rad=float(np.radians(plan.tilt_deg)),
        info={"plan": plan.as_dict(), "waypoints_xy": np.round(waypoints_xy, 4).tolist()},
    )
