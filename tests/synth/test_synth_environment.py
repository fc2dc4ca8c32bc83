"""Environment models: strength 0 is clean, the strength sweeps the look, seeds repeat."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from logproc.synth import ENVIRONMENTS, FrameContext, RenderOutput, Scene, SynthPlan
from logproc.synth.environment import srgb8_from_linear
from logproc.synth.render import render


def _ctx(plan: SynthPlan, t: float, seed: int = 0) -> FrameContext:
    traj = plan.map_traj
    return FrameContext(0, t, plan.camera, traj.pose(t), lambda dt: traj.pose(t + dt), np.random.default_rng(seed))


@pytest.fixture(scope="module")
def frame(small_plan: SynthPlan, small_scene: Scene) -> RenderOutput:
    return render(small_scene, small_plan.camera, small_plan.map_traj.pose(1.0))


@pytest.mark.parametrize("env", ["underwater", "planetary", "indoor", "clear"])
def test_strength_zero_is_the_clean_render(env: str, frame: RenderOutput, small_plan: SynthPlan) -> None:
    out = ENVIRONMENTS[env].model.apply(frame, _ctx(small_plan, 1.0), 0.0)
    scale = out.mean() / frame.radiance.mean()  # planetary keeps its exposure
    np.testing.assert_allclose(out, frame.radiance * scale, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("env", ["underwater", "planetary", "indoor", "clear"])
def test_seeded_and_different_per_frame(env: str, frame: RenderOutput, small_plan: SynthPlan) -> None:
    model = ENVIRONMENTS[env].model
    a = model.apply(frame, _ctx(small_plan, 1.0, seed=1), 1.0)
    b = model.apply(frame, _ctx(small_plan, 1.0, seed=1), 1.0)
    c = model.apply(frame, _ctx(small_plan, 1.0, seed=2), 1.0)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).mean() > 1e-4  # noise (and snow) differ between frames


def _contrast(img: np.ndarray) -> float:
    gray = img.mean(axis=2)
    return float(gray.std() / max(gray.mean(), 1e-6))


def test_underwater_attenuates_red_and_loses_contrast_with_strength(frame: RenderOutput, small_plan: SynthPlan) -> None:
    model = ENVIRONMENTS["underwater"].model
    reds = []
    for s in (0.0, 0.5, 1.0, 2.0):
        img = model.apply(frame, _ctx(small_plan, 1.0), s)
        reds.append(img[..., 0].mean() / img[..., 1].mean())
    assert all(a > b for a, b in itertools.pairwise(reds))  # red goes first
    assert reds[-1] < 0.5 * reds[0]
    # Scatter, blur, snow and noise bury the scene's structure: the degraded image explains
    # less and less of the clean one.
    clean = frame.radiance.mean(axis=2).ravel()
    corr = [
        float(np.corrcoef(clean, model.apply(frame, _ctx(small_plan, 1.0), s).mean(axis=2).ravel())[0, 1])
        for s in (0.5, 1.0, 2.0)
    ]
    assert corr[0] > corr[1] > corr[2]


def test_planetary_haze_tends_to_the_dust_colour(frame: RenderOutput, small_plan: SynthPlan) -> None:
    model = ENVIRONMENTS["planetary"].model
    clean = model.apply(frame, _ctx(small_plan, 1.0), 0.0)
    hazy = model.apply(frame, _ctx(small_plan, 1.0), 4.0)
    airlight = np.asarray(model.airlight)  # type: ignore[attr-defined]
    assert np.abs(hazy.mean(axis=(0, 1)) - airlight).sum() < np.abs(clean.mean(axis=(0, 1)) - airlight).sum()
    assert _contrast(hazy) < _contrast(clean)


def test_indoor_is_dim_and_motion_blurred(frame: RenderOutput, small_plan: SynthPlan) -> None:
    model = ENVIRONMENTS["indoor"].model
    clean = model.apply(frame, _ctx(small_plan, 1.0), 0.0)
    dim = model.apply(frame, _ctx(small_plan, 1.0), 1.0)
    assert dim.mean() < 0.8 * clean.mean()
    # The map pass flies along x (image vertical at heading 0): blur along the motion lowers
    # the image gradients along it more than across.
    vel = small_plan.map_traj.velocities_xyz(1.0)[0]
    assert abs(vel[0]) > abs(vel[1])
    blur_only = model._motion_blur(clean, frame, _ctx(small_plan, 1.0), 0.06)  # type: ignore[attr-defined]
    along = lambda im: float(np.abs(np.diff(im.mean(axis=2), axis=0)).mean())  # noqa: E731
    across = lambda im: float(np.abs(np.diff(im.mean(axis=2), axis=1)).mean())  # noqa: E731
    assert along(blur_only) / along(clean) < across(blur_only) / across(clean)


def test_srgb_encoding_is_monotone_and_clipped() -> None:
    ramp = np.linspace(-0.2, 1.2, 300, dtype=np.float32).reshape(1, -1, 1).repeat(3, axis=2)
    out = srgb8_from_linear(ramp)
    assert out.dtype == np.uint8
    assert out[0, 0, 0] == 0 and out[0, -1, 0] == 255
    assert (np.diff(out[0, :, 0].astype(int)) >= 0).all()
    assert srgb8_from_linear(np.full((1, 1, 3), 0.214, np.float32))[0, 0, 0] == pytest.approx(128, abs=1)
