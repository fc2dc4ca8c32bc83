"""The deterministic plan of a simulation (camera, trajectories, frame times, site bounds),
the site it is rendered in, and the check that its cameras clear the terrain."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from logproc.errors import SynthError
from logproc.geometry import Camera, Pose
from logproc.synth.config import SynthConfig
from logproc.synth.environment import ENVIRONMENTS
from logproc.synth.scene import F64, Scene
from logproc.synth.terrain import build_scene
from logproc.synth.trajectory import (
    PassPlan,
    Trajectory,
    lawnmower_waypoints,
    loop_waypoints,
    path_trajectory,
)

TEXEL_BUDGET = 16_000_000


#: least height (m) of a camera above the terrain under it.
MIN_CLEARANCE_M = 0.3


@dataclass(frozen=True)
class SynthPlan:
    """The deterministic part of a simulation: camera, trajectories, frame times, site bounds."""

    config: SynthConfig
    camera: Camera
    map_traj: Trajectory
    mission_traj: Trajectory
    map_times_s: F64
    mission_times_s: F64
    imu_times_s: F64
    bounds_xy: tuple[float, float, float, float]
    survey_xy: tuple[float, float, float, float]
    texel_m: float
    layout: dict[str, Any]

    def map_poses(self) -> list[Pose]:
        return self.map_traj.poses(self.map_times_s)

    def mission_poses(self) -> list[Pose]:
        return self.mission_traj.poses(self.mission_times_s)


def make_camera(width: int, height: int, hfov_deg: float) -> Camera:
    """Pinhole camera, square pixels, principal point at the image centre (OpenCV pixels)."""
    fx = width / 2.0 / np.tan(np.radians(hfov_deg) / 2.0)
    return Camera(width, height, fx, fx, (width - 1) / 2.0, (height - 1) / 2.0)


def _footprint_bounds(camera: Camera, poses: list[Pose], ground_z: float) -> tuple[float, float, float, float]:
    """xy bounds of the image corners projected onto the plane z = ground_z."""
    w, h = camera.width - 1.0, camera.height - 1.0
    corners = np.array([[0, 0], [w, 0], [0, h], [w, h]], dtype=np.float64)
    d_cam = np.column_stack([(corners[:, 0] - camera.cx) / camera.fx, (corners[:, 1] - camera.cy) / camera.fy, np.ones(4)])
    pts = []
    for p in poses:
        d = d_cam @ p.rotation.T
        t = (ground_z - p.translation[2]) / np.minimum(d[:, 2], -1e-3)
        pts.append(p.translation[:2] + t[:, None] * d[:, :2])
    allp = np.vstack(pts)
    return float(allp[:, 0].min()), float(allp[:, 1].min()), float(allp[:, 0].max()), float(allp[:, 1].max())


def _look_offset(altitude_m: float, tilt_deg: float, heading_deg: float) -> F64:
    """Where a camera tilted forward looks (xy, from the camera's foot) over flat ground."""
    h = np.radians(heading_deg)
    return np.asarray(altitude_m * np.tan(np.radians(tilt_deg)) * np.array([np.cos(h), np.sin(h)]), dtype=np.float64)


def _cross_waypoints(n_lanes: int, lane: float, spacing: float, footprint_w: float, length: float) -> F64:
    """Lanes along y across a survey of ``n_lanes`` lanes along x (local frame), spread over
    the lanes' length, as many as a path of ``length`` metres flies (2 to 10); they end a
    little inside the outer lanes, so the mission's wider view stays on surveyed ground."""
    half = max(0.5 * (n_lanes - 1) * spacing - 0.1 * footprint_w, 0.2 * footprint_w)
    count = int(np.clip(round((length - 0.8 * lane) / (2.0 * half)), 2, 10))
    pts = []
    for k, x in enumerate(np.linspace(-0.4 * lane, 0.4 * lane, count)):
        ya, yb = (-half, half) if k % 2 == 0 else (half, -half)
        pts += [(x, ya), (x, yb)]
    return np.asarray(pts, dtype=np.float64)


def plan_simulation(config: SynthConfig) -> SynthPlan:
    """Camera, trajectories and site bounds for ``config`` (cheap; no rendering)."""
    config.validate()
    cam = make_camera(config.width, config.height, config.hfov_deg)
    rng = np.random.default_rng([config.seed, 0x7EA7])
    n, m = config.frames, config.resolved_mission_frames
    step = config.speed_mps / config.rate_hz
    duration = (n - 1) / config.rate_hz
    mission_duration = (m - 1) / config.rate_hz
    # Survey: lanes along the map heading with ~55 % side overlap at the map altitude.
    footprint_w = 2.0 * config.map_altitude_m * np.tan(np.radians(config.hfov_deg) / 2.0)
    spacing = 0.45 * footprint_w
    n_lanes = int(np.clip(round(np.sqrt(n / 12.0)), 2, 6)) if config.survey_lanes is None else config.survey_lanes
    lane = max(((n - 1) * step - (n_lanes - 1) * spacing) / n_lanes, 2.0 * step)
    rot = np.radians(config.map_heading_deg)
    c, s = np.cos(rot), np.sin(rot)
    turn = np.array([[c, -s], [s, c]])
    map_wp = lawnmower_waypoints(n_lanes, lane, spacing) @ turn.T
    map_plan = PassPlan(config.map_altitude_m, config.speed_mps, config.map_heading_deg, config.map_tilt_deg)
    map_traj = path_trajectory(map_wp, duration, map_plan, rng)
    # Mission: a loop over the surveyed block (legs crossing the lanes, legs parallel to them),
    # higher, at another heading, camera tilted forward.
    half_x = max(0.35 * lane, 1.5 * step)
    half_y = max(0.4 * (n_lanes - 1) * spacing, 1.5 * step)
    if config.mission_pattern == "loop":
        mission_wp = loop_waypoints(half_x, half_y, laps=int(np.ceil((m - 1) * step / (4 * (half_x + half_y)))) + 1) @ turn.T
    else:
        if config.mission_pattern == "reverse":
            local_wp = lawnmower_waypoints(n_lanes, lane, spacing)[::-1]
        else:
            local_wp = _cross_waypoints(n_lanes, lane, spacing, footprint_w, (m - 1) * step)
        mission_wp = local_wp @ turn.T + _look_offset(config.map_altitude_m, config.map_tilt_deg, config.map_heading_deg) - _look_offset(
            config.mission_altitude_m, config.mission_tilt_deg, config.map_heading_deg + config.mission_heading_deg
        )
    mission_plan = PassPlan(
        config.mission_altitude_m, config.speed_mps,
        config.map_heading_deg + config.mission_heading_deg, config.mission_tilt_deg,
        heading_wobble_deg=4.0, attitude_wobble_deg=2.0, altitude_wobble_m=0.08,
    )
    mission_traj = path_trajectory(mission_wp, mission_duration, mission_plan, rng)
    map_times = np.arange(n) / config.rate_hz
    mission_times = np.arange(m) / config.rate_hz
    imu_count = int(np.floor(mission_duration * config.imu_rate_hz + 1e-9)) + 1
    imu_times = np.arange(imu_count) / config.imu_rate_hz
    low = -0.3  # below most terrain: the widest footprint
    poses = map_traj.poses(map_times) + mission_traj.poses(mission_times)
    xmin, ymin, xmax, ymax = _footprint_bounds(cam, poses, low)
    margin = 0.5
    bounds = (xmin - margin, ymin - margin, xmax + margin, ymax + margin)
    sxy = np.vstack([map_wp, mission_wp])
    survey = (float(sxy[:, 0].min()), float(sxy[:, 1].min()), float(sxy[:, 0].max()), float(sxy[:, 1].max()))
    # Texels about one pixel footprint at the closest range the passes see.
    closest = min(config.map_altitude_m, config.mission_altitude_m) - 0.4
    texel = max(closest / cam.fx, 0.0015)
    # Memory: at most ~TEXEL_BUDGET texels (16 bytes each, + 1/3 for the mip levels); big
    # sites at high resolution get coarser texels (slightly softer close-ups) instead of failing.
    area = (bounds[2] - bounds[0]) * (bounds[3] - bounds[1])
    texel = max(texel, float(np.sqrt(area / TEXEL_BUDGET)))
    layout = {
        "mission_pattern": config.mission_pattern,
        "survey_lanes": n_lanes,
        "lane_length_m": lane,
        "lane_spacing_m": spacing,
        "mission_loop_half_xy_m": [half_x, half_y],
        "frame_step_m": step,
        "texel_m": texel,
    }
    return SynthPlan(config, cam, map_traj, mission_traj, map_times, mission_times, imu_times, bounds, survey, texel, layout)


def build_site(plan: SynthPlan) -> Scene:
    """The scene of a plan (procedural, seeded)."""
    cfg = plan.config
    env = ENVIRONMENTS[cfg.env]
    scene = build_scene(
        cfg.resolved_terrain, plan.bounds_xy, plan.survey_xy, texel_m=plan.texel_m, seed=cfg.seed,
        texture=[Path(p) for p in cfg.textures] or None, texture_m_per_px=cfg.texture_m_per_px,
        texture_crop=cfg.texture_crop, texture_oblique=cfg.texture_oblique, relief=cfg.relief, boulders=cfg.boulders,
    )
    scene.env = cfg.env
    scene.info["terrain"] = cfg.resolved_terrain
    scene.sky_rgb = env.sky_rgb
    return scene


def check_clearance(scene: Scene, plan: SynthPlan) -> None:
    """Refuse a plan whose cameras come closer than ``MIN_CLEARANCE_M`` to the terrain."""
    for label, poses in (("map", plan.map_poses()), ("mission", plan.mission_poses())):
        centres = np.array([p.translation for p in poses])
        clearance = centres[:, 2] - scene.height_at(centres[:, :2])
        worst = int(np.argmin(clearance))
        if clearance[worst] < MIN_CLEARANCE_M:
            raise SynthError(
                f"the {label} pass's camera {clearance[worst]:.2f} m above the terrain at frame {worst}",
                hint=f"fly higher or use less relief (at least {MIN_CLEARANCE_M} m)",
            )


def optical_axis_ranges(scene: Scene, poses: list[Pose]) -> F64:
    """Distance (m) from each camera centre to the terrain point on its optical axis (inf: none)."""
    origins = np.array([p.translation for p in poses])
    axes = np.array([p.rotation[:, 2] for p in poses])
    t, _hit = scene.surface_point(origins, axes)
    return np.asarray(t, dtype=np.float64)
