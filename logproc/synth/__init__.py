"""The scene simulator: sites with exact geometry, survey and mission passes, IMU, degradation.

Entry point: :func:`simulate` (config -> recordings in a folder); :func:`load_scene` rebuilds
the exact site of a simulation from its ``scene.json``. Modules: ``scene`` (height field +
texture, ray casting), ``terrain`` (procedural sites per environment; builders in
``sites_outdoor`` and ``sites_indoor``, shared shapes in ``site_layers``), ``render``,
``trajectory``, ``imu``, ``environment`` (degradation models), ``config``, ``plan`` and
``mission`` (the config, its deterministic plan, and the run that writes the recordings). (The
renderer is ``logproc.synth.render.render``; it is not re-exported, so the module name stays
importable.)
"""

from __future__ import annotations

from logproc.synth.config import FORMATS, TOPICS, SynthConfig
from logproc.synth.environment import ENVIRONMENTS, Environment, EnvironmentModel, FrameContext
from logproc.synth.imu import ImuNoise, ideal_imu, integrate_imu, simulate_imu
from logproc.synth.mission import SynthOutput, load_config, load_scene, render_frame, simulate
from logproc.synth.plan import SynthPlan, build_site, make_camera, plan_simulation
from logproc.synth.render import RenderOutput
from logproc.synth.scene import HeightField, Scene
from logproc.synth.trajectory import PassPlan, Trajectory

__all__ = [
    "ENVIRONMENTS",
    "FORMATS",
    "TOPICS",
    "Environment",
    "EnvironmentModel",
    "FrameContext",
    "HeightField",
    "ImuNoise",
    "PassPlan",
    "RenderOutput",
    "Scene",
    "SynthConfig",
    "SynthOutput",
    "SynthPlan",
    "Trajectory",
    "build_site",
    "ideal_imu",
    "integrate_imu",
    "load_config",
    "load_scene",
    "make_camera",
    "plan_simulation",
    "render_frame",
    "simulate",
    "simulate_imu",
]
