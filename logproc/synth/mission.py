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
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from logproc import files
from logproc.errors import SynthError
from logproc.geometry import NS_PER_S, Camera, Pose
from logproc.progress import Progress
from logproc.provenance import versions
from logproc.records import ImuSample, PoseSample
from logproc.synth.config import TOPICS
from logproc.synth.config import SynthConfig as SynthConfig  # callers import it with simulate
from logproc.synth.environment import ENVIRONMENTS, FrameContext, srgb8_from_linear
from logproc.synth.imu import ImuData, simulate_imu
from logproc.synth.plan import (
    SynthPlan,
    build_site,
    check_clearance,
    optical_axis_ranges,
    plan_simulation,
)
from logproc.synth.render import render
from logproc.synth.scene import F64, Scene
from logproc.synth.trajectory import Trajectory

MAP_EPOCH_NS = 1_700_000_000 * NS_PER_S
MISSION_EPOCH_NS = 1_700_086_400 * NS_PER_S  # one day later
CAMERA_FRAME = "camera"
WORLD_FRAME = "map"
SCENE_JSON = "scene.json"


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
