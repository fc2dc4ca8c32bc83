"""Simulate a site, a mapping survey and a mission: :func:`simulate` writes the recordings.

Outputs in ``out_dir`` (fixed names; ``<ext>`` is ``.mcap``, ``.bag``, or nothing for a ROS 2
bag folder):

- ``map<ext>``: images, camera_info, ``/gt/camera_pose`` (PoseStamped world_from_cam, "map")
- ``mission<ext>``: images, camera_info, ``/imu/data`` (no poses)
- ``mission_gt<ext>``: the mission's ``/gt/camera_pose``
- ``map_gt.tum``, ``mission_gt.tum``: ``t tx ty tz qx qy qz qw`` (world_from_cam)
- ``scene.json``: config, seed, strength, intrinsics, versions, plans, IMU biases (no clock)

Everything is a function of the config (seeded): rerunning gives identical files, and
:func:`load_scene` rebuilds the exact geometry from ``scene.json``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from logproc import files
from logproc.errors import SynthError
from logproc.geometry import NS_PER_S, Camera, Pose
from logproc.progress import Progress
from logproc.provenance import versions
from logproc.records import ImuSample, PoseSample
from logproc.synth.environment import ENVIRONMENTS, FrameContext, srgb8_from_linear
from logproc.synth.imu import ImuData, ImuNoise, simulate_imu
from logproc.synth.render import render
from logproc.synth.scene import F64, Scene
from logproc.synth.terrain import TERRAINS, build_scene
from logproc.synth.trajectory import (
    PassPlan,
    Trajectory,
    lawnmower_waypoints,
    loop_waypoints,
    path_trajectory,
)

FORMATS = ("mcap-ros2", "mcap-protobuf", "bag1", "bag2")
MAP_EPOCH_NS = 1_700_000_000 * NS_PER_S
MISSION_EPOCH_NS = 1_700_086_400 * NS_PER_S  # one day later
CAMERA_FRAME = "camera"
WORLD_FRAME = "map"
SCENE_JSON = "scene.json"
TEXEL_BUDGET = 16_000_000
MISSION_PATTERNS = ("loop", "reverse", "cross")
#: least height (m) of a camera above the terrain under it.
MIN_CLEARANCE_M = 0.3


@dataclass(frozen=True)
class Topics:
    image: str
    camera_info: str
    imu: str = "/imu/data"
    gt_pose: str = "/gt/camera_pose"


#: topic names per container, as in the benchmark data (Foxglove names for protobuf).
TOPICS: dict[str, Topics] = {
    "mcap-ros2": Topics("/camera/image/compressed", "/camera/camera_info"),
    "mcap-protobuf": Topics("/camera/image", "/camera/calibration"),
    "bag1": Topics("/camera/image/compressed", "/camera/camera_info"),
    "bag2": Topics("/camera/image/compressed", "/camera/camera_info"),
}


@dataclass(frozen=True)
class SynthConfig:
    """Everything a simulation depends on (with the seed, it fixes every output byte).

    ``frames`` is per pass (map and mission each). ``strength`` None takes the environment's
    default (1). Altitudes are above the mean terrain (z = 0), headings in degrees from +x;
    the mission flies ``mission_heading_deg`` off the survey heading (XFeat is not rotation
    invariant: keep it under ~30 deg unless the features are). ``map_strength`` None uses
    ``strength`` for the map too. ``strength_variation`` > 0 makes the mission's strength vary
    smoothly over time (passing turbidity, dust, dimmer aisles): frame j gets
    ``strength * (1 + strength_variation * v_j)``, ``v`` seeded, smooth (~1 s), in [-1, 1].

    The ground: ``terrain`` names a builder of ``terrain.TERRAINS`` (None: the environment's
    own), ``relief`` scales its large-scale relief, ``boulders`` adds big rocks per m^2.
    ``texture`` is a photo or several (a mosaic, see ``terrain.build_scene``), laid at
    ``texture_m_per_px``, rectified to a top view when ``texture_oblique`` (the photos' hfov
    and pitch below the horizon, degrees) and cut to ``texture_crop`` (x0, y0, x1, y1 fractions).
    ``mission_pattern``: ``loop`` circles the surveyed block (legs along and across the
    lanes); ``reverse`` flies the survey's lanes backwards; ``cross`` flies lanes across
    them. The last two aim the mission's view (tilt) at the ground the survey looked at.
    ``survey_lanes`` fixes the survey's lane count (None: ~sqrt(frames / 12), 2 to 6).
    """

    env: str = "underwater"
    frames: int = 60
    width: int = 640
    height: int = 480
    seed: int = 0
    strength: float | None = None
    map_strength: float | None = None
    strength_variation: float = 0.0
    fmt: str = "mcap-ros2"
    texture: str | tuple[str, ...] | None = None
    rate_hz: float = 5.0
    imu_rate_hz: float = 100.0
    hfov_deg: float = 70.0
    jpeg_quality: int = 90
    speed_mps: float = 1.0
    map_altitude_m: float = 2.0
    mission_altitude_m: float = 2.6
    map_heading_deg: float = 0.0
    mission_heading_deg: float = 15.0
    map_tilt_deg: float = 0.0
    mission_tilt_deg: float = 12.0
    imu_noise: ImuNoise = field(default_factory=ImuNoise)
    terrain: str | None = None
    relief: float = 1.0
    boulders: float = 0.0
    texture_m_per_px: float | None = None
    texture_crop: tuple[float, float, float, float] | None = None
    texture_oblique: tuple[float, float] | None = None
    mission_pattern: str = "loop"
    survey_lanes: int | None = None

    def validate(self) -> None:
        if self.env not in ENVIRONMENTS:
            raise SynthError(f"unknown environment {self.env!r}", hint=f"use one of {', '.join(ENVIRONMENTS)}")
        if self.fmt not in FORMATS:
            raise SynthError(f"unknown format {self.fmt!r}", hint=f"use one of {', '.join(FORMATS)}")
        if self.frames < 2:
            raise SynthError(f"need at least 2 frames per pass, got {self.frames}")
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise SynthError(f"image size {self.width}x{self.height} out of range", hint="use e.g. 640x480")
        if not 5.0 <= self.rate_hz <= 20.0:
            raise SynthError(f"camera rate {self.rate_hz} Hz outside 5-20 Hz")
        if not 50.0 <= self.imu_rate_hz <= 1000.0:
            raise SynthError(f"IMU rate {self.imu_rate_hz} Hz outside 50-1000 Hz")
        for name in ("strength", "map_strength"):
            value = getattr(self, name)
            if value is not None and not (0.0 <= value <= 5.0):
                raise SynthError(f"{name} {value} outside 0-5")
        if not 0.0 <= self.strength_variation <= 1.0:
            raise SynthError(f"strength_variation {self.strength_variation} outside 0-1")
        if min(self.map_altitude_m, self.mission_altitude_m) < 0.8:
            raise SynthError("altitudes must be at least 0.8 m (the terrain has 0.5 m rocks)")
        if not 1 <= self.jpeg_quality <= 100:
            raise SynthError(f"jpeg quality {self.jpeg_quality} outside 1-100")
        for photo in self.textures:
            if not Path(photo).is_file():
                raise SynthError("texture image not found", path=photo, hint="give an existing image file")
        if self.terrain is not None and self.terrain not in TERRAINS:
            raise SynthError(f"unknown terrain {self.terrain!r}", hint=f"use one of {', '.join(TERRAINS)}")
        if not 0.0 <= self.relief <= 5.0:
            raise SynthError(f"relief {self.relief} outside 0-5")
        if not 0.0 <= self.boulders <= 2.0:
            raise SynthError(f"boulders {self.boulders} per m^2 outside 0-2")
        if self.texture_m_per_px is not None and not 1e-4 <= self.texture_m_per_px <= 0.1:
            raise SynthError(f"texture_m_per_px {self.texture_m_per_px} outside 0.0001-0.1")
        if self.texture_crop is not None:
            x0, y0, x1, y1 = self.texture_crop
            if not (0.0 <= x0 < x1 <= 1.0 and 0.0 <= y0 < y1 <= 1.0):
                raise SynthError(f"texture_crop {list(self.texture_crop)} is not 0 <= x0 < x1 <= 1, 0 <= y0 < y1 <= 1")
        if self.texture_oblique is not None:
            hfov, pitch = self.texture_oblique
            if not (10.0 <= hfov <= 150.0 and 5.0 <= pitch <= 90.0):
                raise SynthError(f"texture_oblique {list(self.texture_oblique)}: hfov 10-150 deg, pitch 5-90 deg")
        if self.survey_lanes is not None and not 2 <= self.survey_lanes <= 8:
            raise SynthError(f"survey_lanes {self.survey_lanes} outside 2-8")
        if self.mission_pattern not in MISSION_PATTERNS:
            raise SynthError(f"unknown mission pattern {self.mission_pattern!r}", hint=f"use one of {', '.join(MISSION_PATTERNS)}")

    @property
    def textures(self) -> tuple[str, ...]:
        """The texture photos (none, one or several)."""
        if self.texture is None:
            return ()
        return (self.texture,) if isinstance(self.texture, str) else tuple(self.texture)

    @property
    def resolved_terrain(self) -> str:
        return ENVIRONMENTS[self.env].terrain if self.terrain is None else self.terrain

    @property
    def resolved_strength(self) -> float:
        return ENVIRONMENTS[self.env].default_strength if self.strength is None else float(self.strength)

    @property
    def resolved_map_strength(self) -> float:
        return self.resolved_strength if self.map_strength is None else float(self.map_strength)

    def mission_strengths(self) -> F64:
        """Strength (frames,) of each mission frame (constant unless ``strength_variation``)."""
        base = self.resolved_strength
        if self.strength_variation <= 0:
            return np.full(self.frames, base)
        rng = np.random.default_rng([self.seed, 0x5E7])
        pad = 16
        raw = rng.standard_normal(self.frames + 2 * pad)
        sigma = max(self.rate_hz, 1.0)  # about a second of frames
        taps = np.arange(-3 * int(sigma), 3 * int(sigma) + 1)
        kernel = np.exp(-0.5 * (taps / sigma) ** 2)
        smooth = np.convolve(raw, kernel / kernel.sum(), mode="same")[pad : pad + self.frames]
        v = smooth / max(float(np.abs(smooth).max()), 1e-12)
        return np.clip(base * (1.0 + self.strength_variation * v), 0.0, 5.0)

    @property
    def ext(self) -> str:
        return {"mcap-ros2": ".mcap", "mcap-protobuf": ".mcap", "bag1": ".bag", "bag2": ""}[self.fmt]

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(data: dict[str, Any]) -> SynthConfig:
        known = {f.name for f in dataclasses.fields(SynthConfig)}
        unknown = set(data) - known
        if unknown:
            raise SynthError(f"unknown config keys {sorted(unknown)}")
        values = dict(data)
        if isinstance(values.get("imu_noise"), dict):
            values["imu_noise"] = ImuNoise(**values["imu_noise"])
        for key in ("texture", "texture_crop", "texture_oblique"):  # JSON lists back to the tuples they were
            if isinstance(values.get(key), list):
                values[key] = tuple(values[key])
        return SynthConfig(**values)

    def digest(self) -> str:
        text = json.dumps(self.as_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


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


@dataclass(frozen=True)
class SynthOutput:
    """Paths written by :func:`simulate` and the ground truth it used."""

    out_dir: Path
    map_path: Path
    mission_path: Path
    mission_gt_path: Path
    map_gt_tum: Path
    mission_gt_tum: Path
    scene_json: Path
    camera: Camera
    map_gt: list[PoseSample]
    mission_gt: list[PoseSample]
    imu: list[ImuSample]
    skipped: bool = False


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
    n = config.frames
    step = config.speed_mps / config.rate_hz
    duration = (n - 1) / config.rate_hz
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
        mission_wp = loop_waypoints(half_x, half_y, laps=int(np.ceil((n - 1) * step / (4 * (half_x + half_y)))) + 1) @ turn.T
    else:
        if config.mission_pattern == "reverse":
            local_wp = lawnmower_waypoints(n_lanes, lane, spacing)[::-1]
        else:
            local_wp = _cross_waypoints(n_lanes, lane, spacing, footprint_w, (n - 1) * step)
        mission_wp = local_wp @ turn.T + _look_offset(config.map_altitude_m, config.map_tilt_deg, config.map_heading_deg) - _look_offset(
            config.mission_altitude_m, config.mission_tilt_deg, config.map_heading_deg + config.mission_heading_deg
        )
    mission_plan = PassPlan(
        config.mission_altitude_m, config.speed_mps,
        config.map_heading_deg + config.mission_heading_deg, config.mission_tilt_deg,
        heading_wobble_deg=4.0, attitude_wobble_deg=2.0, altitude_wobble_m=0.08,
    )
    mission_traj = path_trajectory(mission_wp, duration, mission_plan, rng)
    map_times = np.arange(n) / config.rate_hz
    mission_times = np.arange(n) / config.rate_hz
    imu_count = int(np.floor(duration * config.imu_rate_hz + 1e-9)) + 1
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


def render_frame(
    scene: Scene, plan: SynthPlan, traj: Trajectory, time_s: float, index: int, pass_code: int, strength: float
) -> np.ndarray:
    """One recorded frame (H, W, 3) uint8 RGB at ``time_s`` of ``traj``."""
    cfg = plan.config
    pose = traj.pose(time_s)
    out = render(scene, plan.camera, pose)
    ctx = FrameContext(
        index=index,
        time_s=time_s,
        camera=plan.camera,
        world_from_cam=pose,
        pose_at=lambda dt: traj.pose(time_s + dt),
        rng=np.random.default_rng([cfg.seed, pass_code, index]),
    )
    linear = ENVIRONMENTS[cfg.env].model.apply(out, ctx, strength)
    return srgb8_from_linear(linear)


def _imu_samples(plan: SynthPlan) -> tuple[list[ImuSample], ImuData]:
    cfg = plan.config
    data = simulate_imu(plan.mission_traj, plan.imu_times_s, cfg.imu_noise, np.random.default_rng([cfg.seed, 0x1A0]))
    samples = []
    for t, g, a in zip(data.times_s, data.gyro, data.accel, strict=True):
        stamp = MISSION_EPOCH_NS + round(t * NS_PER_S)
        samples.append(ImuSample(stamp, stamp, CAMERA_FRAME, g.copy(), a.copy()))
    return samples, data


def _gt_samples(epoch_ns: int, times_s: F64, poses: list[Pose]) -> list[PoseSample]:
    out = []
    for t, p in zip(times_s, poses, strict=True):
        stamp = epoch_ns + round(float(t) * NS_PER_S)
        out.append(PoseSample(stamp, stamp, WORLD_FRAME, CAMERA_FRAME, p))
    return out



def _write_json(path: Path, data: dict[str, Any]) -> None:
    files.write_atomic(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def _outputs(out_dir: Path, cfg: SynthConfig) -> dict[str, Path]:
    return {
        "map": out_dir / f"map{cfg.ext}",
        "mission": out_dir / f"mission{cfg.ext}",
        "mission_gt": out_dir / f"mission_gt{cfg.ext}",
        "map_gt_tum": out_dir / "map_gt.tum",
        "mission_gt_tum": out_dir / "mission_gt.tum",
        "scene_json": out_dir / SCENE_JSON,
    }


def simulate(
    config: SynthConfig, out_dir: str | Path, *, overwrite: bool = False, quiet: bool = True
) -> SynthOutput:
    """Render the map and mission passes of ``config`` into ``out_dir`` (see module docs).

    Work already done is skipped: when ``scene.json`` holds the same config and every output
    exists, nothing is rendered again (unless ``overwrite``).
    """
    from logproc.io.pose_files import write_tum
    from logproc.io.writer import RecordingWriter

    out = Path(out_dir)
    plan = plan_simulation(config)
    cfg = plan.config
    paths = _outputs(out, cfg)
    map_gt = _gt_samples(MAP_EPOCH_NS, plan.map_times_s, plan.map_poses())
    mission_gt = _gt_samples(MISSION_EPOCH_NS, plan.mission_times_s, plan.mission_poses())
    imu, imu_data = _imu_samples(plan)

    def result(skipped: bool) -> SynthOutput:
        return SynthOutput(
            out, paths["map"], paths["mission"], paths["mission_gt"], paths["map_gt_tum"],
            paths["mission_gt_tum"], paths["scene_json"], plan.camera, map_gt, mission_gt, imu, skipped,
        )

    if not overwrite and _done(paths, cfg):
        return result(True)
    scene = build_site(plan)
    check_clearance(scene, plan)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise SynthError(f"cannot create output folder: {err.strerror}", path=out) from err
    topics = TOPICS[cfg.fmt]
    meta = {"generator": "logproc synth", "env": cfg.env, "seed": str(cfg.seed), "config_digest": cfg.digest()}
    fmt = cast(Any, cfg.fmt)

    def write_pass(
        path: Path, traj: Trajectory, times: F64, epoch: int, pass_code: int, strengths: F64,
        gt: list[PoseSample] | None, imu_samples: list[ImuSample], label: str,
    ) -> None:
        k = 0
        with (
            RecordingWriter(path, fmt, profile_metadata={**meta, "pass": label}) as writer,
            Progress(f"synth {label}", total=len(times), quiet=quiet) as progress,
        ):
            for i, t in enumerate(times):
                stamp = epoch + round(float(t) * NS_PER_S)
                while k < len(imu_samples) and imu_samples[k].stamp_ns <= stamp:
                    writer.write_imu(topics.imu, imu_samples[k])
                    k += 1
                image = render_frame(scene, plan, traj, float(t), i, pass_code, float(strengths[i]))
                writer.write_camera_info(topics.camera_info, stamp, stamp, plan.camera, CAMERA_FRAME)
                writer.write_image(topics.image, stamp, stamp, image, CAMERA_FRAME, jpeg_quality=cfg.jpeg_quality)
                if gt is not None:
                    writer.write_pose(topics.gt_pose, gt[i])
                progress.advance()
            for sample in imu_samples[k:]:
                writer.write_imu(topics.imu, sample)

    map_strengths = np.full(cfg.frames, cfg.resolved_map_strength)
    write_pass(paths["map"], plan.map_traj, plan.map_times_s, MAP_EPOCH_NS, 1, map_strengths, map_gt, [], "map")
    write_pass(paths["mission"], plan.mission_traj, plan.mission_times_s, MISSION_EPOCH_NS, 2, cfg.mission_strengths(), None, imu, "mission")
    with RecordingWriter(paths["mission_gt"], fmt, profile_metadata={**meta, "pass": "mission_gt"}) as writer:
        for sample in mission_gt:
            writer.write_pose(topics.gt_pose, sample)
    write_tum(paths["map_gt_tum"], map_gt)
    write_tum(paths["mission_gt_tum"], mission_gt)
    _write_json(paths["scene_json"], _scene_record(plan, scene, imu_data, paths))
    return result(False)


def _ranges(values: F64) -> list[float | None]:
    return [round(float(v), 6) if np.isfinite(v) else None for v in values]


def _scene_record(plan: SynthPlan, scene: Scene, imu: ImuData, paths: dict[str, Path]) -> dict[str, Any]:
    cfg = plan.config
    cam = plan.camera
    map_ranges = _ranges(optical_axis_ranges(scene, plan.map_poses()))
    mission_ranges = _ranges(optical_axis_ranges(scene, plan.mission_poses()))
    return {
        "generator": "logproc synth",
        "config": cfg.as_dict(),
        "config_digest": cfg.digest(),
        "seed": cfg.seed,
        "strength": cfg.resolved_strength,
        "map_strength": cfg.resolved_map_strength,
        "mission_strengths": [round(float(v), 6) for v in cfg.mission_strengths()],
        "environment": ENVIRONMENTS[cfg.env].description,
        "versions": versions(),
        "camera": {
            "width": cam.width, "height": cam.height, "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
            "distortion_model": "none", "frame_id": CAMERA_FRAME,
        },
        "topics": dataclasses.asdict(TOPICS[cfg.fmt]),
        "files": {name: p.name for name, p in paths.items()},
        "world": {"frame_id": WORLD_FRAME, "axes": "x east, y north, z up (m); terrain z = h(x, y)"},
        "camera_axes": "OpenCV optical frame (x right, y down, z forward); poses are world_from_cam",
        "map": {
            "first_stamp_ns": MAP_EPOCH_NS, "frames": len(plan.map_times_s), "rate_hz": cfg.rate_hz,
            "optical_axis_range_m": map_ranges, **plan.map_traj.info,
        },
        "mission": {
            "first_stamp_ns": MISSION_EPOCH_NS, "frames": len(plan.mission_times_s), "rate_hz": cfg.rate_hz,
            "optical_axis_range_m": mission_ranges, **plan.mission_traj.info,
        },
        "imu": {
            "topic": TOPICS[cfg.fmt].imu, "rate_hz": cfg.imu_rate_hz, "samples": len(imu.times_s),
            "frame_id": CAMERA_FRAME, "gravity_m_s2": 9.81,
            "model": "gyro = body rates, accel = R^T (a - g), g = (0, 0, -9.81) world; constant bias + white noise",
            "noise": dataclasses.asdict(cfg.imu_noise),
            "gyro_bias_rad_s": imu.gyro_bias.tolist(), "accel_bias_m_s2": imu.accel_bias.tolist(),
        },
        "layout": plan.layout,
        "site": {"bounds_xy": list(plan.bounds_xy), "survey_xy": list(plan.survey_xy), **scene.describe()},
    }


def _done(paths: dict[str, Path], cfg: SynthConfig) -> bool:
    if not all(p.exists() for p in paths.values()):
        return False
    try:
        record = json.loads(paths["scene_json"].read_text())
    except (OSError, ValueError):
        return False
    return bool(record.get("config_digest") == cfg.digest())


def load_config(out_dir: str | Path) -> SynthConfig:
    """The config a simulation in ``out_dir`` was made with (from its scene.json)."""
    path = Path(out_dir) / SCENE_JSON
    try:
        record = json.loads(path.read_text())
        return SynthConfig.from_dict(record["config"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise SynthError(f"cannot read the simulation record: {err}", path=path, hint="run logproc synth first") from err


def load_scene(out_dir: str | Path) -> Scene:
    """Rebuild the exact scene (geometry and texture) of a simulation from its scene.json."""
    return build_site(plan_simulation(load_config(out_dir)))
