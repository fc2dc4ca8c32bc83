"""Environment models: how each environment degrades a clean render, seeded, with a strength.

A model maps a :class:`~logproc.synth.render.RenderOutput` (albedo, static light, depth,
normals, view directions) to the linear RGB image the sensor records (H, W, 3), 0..1.
``strength`` 0 gives the clean image (albedo x static light, no noise); 1 is the
environment's default look; larger values are harsher (a test can sweep it).

- underwater: wavelength-dependent attenuation with distance (red first), backscatter veil,
  forward-scatter blur growing with distance, low ambient light with a vehicle lamp
  (hot spot + fall-off), marine snow, sensor noise.
- planetary: dust haze (attenuation toward a dusty airlight), a little dust blur, noise; the
  low sun and hard shadows are in the site's static light (see terrain.py).
- indoor: dim light with a warm cast and vignetting, motion blur from the camera's motion
  during the exposure (per-pixel, from the depth map and the trajectory), high-gain noise.
- clear: sensor noise only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import cv2
import numpy as np

from logproc.geometry import Camera, Pose
from logproc.synth import _kernels as _k
from logproc.synth.render import RenderOutput
from logproc.synth.scene import F32


@dataclass(frozen=True)
class FrameContext:
    """What a model may know about the frame besides its render."""

    index: int
    time_s: float  # since the start of the pass
    camera: Camera
    world_from_cam: Pose
    pose_at: Callable[[float], Pose]  # world_from_cam at time_s + dt (dt in seconds)
    rng: np.random.Generator  # seeded per (recording seed, pass, frame)


class EnvironmentModel(Protocol):
    """Degrades a render into the recorded linear image (H, W, 3) float32 in 0..1."""

    def apply(self, render: RenderOutput, ctx: FrameContext, strength: float) -> F32: ...


def _sensor_noise(
    img: F32, rng: np.random.Generator, shot: float, read: float, pre_gain: float = 1.0, post_gain: float = 1.0
) -> F32:
    """Poisson-Gaussian noise on ``img * pre_gain`` (variance ``shot * I + read**2`` per pixel
    and channel), then ``post_gain`` (a camera's gain after a dim exposure)."""
    if shot <= 0 and read <= 0:
        return np.asarray(img * np.float32(pre_gain * post_gain), dtype=np.float32)
    noise = rng.standard_normal(img.shape, dtype=np.float32)
    sensor: Any = _k.sensor
    return np.asarray(sensor(np.ascontiguousarray(img, dtype=np.float32), noise, pre_gain, shot, read, post_gain))


def _scale_px(camera: Camera) -> float:
    """Pixel sizes in these models are for a 640 px wide image."""
    return camera.width / 640.0


def _optical_axis(ctx: FrameContext) -> F32:
    return np.asarray(ctx.world_from_cam.rotation[:, 2], dtype=np.float32)


#: range (m) given to rays that miss the terrain (sky): far enough to be all medium.
_FAR_M = 50.0


def _finite_range(render: RenderOutput, far: float = _FAR_M) -> F32:
    return np.asarray(np.where(render.hit, render.range_m, far), dtype=np.float32)


class Clear:
    """No medium: sensor noise only (std 0.003 at strength 1)."""

    def apply(self, render: RenderOutput, ctx: FrameContext, strength: float) -> F32:
        img = render.radiance
        return _sensor_noise(img, ctx.rng, 0.0, 0.003 * strength)


@dataclass(frozen=True)
class Underwater:
    """Coastal water: attenuation per channel (R, G, B) in 1/m at strength 1, and the rest."""

    attenuation: tuple[float, float, float] = (0.40, 0.09, 0.065)
    backscatter: tuple[float, float, float] = (0.012, 0.075, 0.095)
    water_depth_m: float = 4.0  # the ambient light's path from the surface
    lamp_power: float = 3.2
    snow_per_frame: float = 140.0  # particles in a 640x480 frame at strength 1

    def apply(self, render: RenderOutput, ctx: FrameContext, strength: float) -> F32:
        s = float(strength)
        if s <= 0:
            return render.radiance
        w = min(s, 1.0)
        beta = np.asarray(self.attenuation, dtype=np.float64) * s
        ambient_tint = np.exp(-beta * self.water_depth_m)
        kernels: Any = _k
        direct, spot = kernels.underwater_direct(
            render.albedo, render.light, render.normals, render.directions, render.range_m,
            _optical_axis(ctx).astype(np.float64), beta, ambient_tint, self.lamp_power, w, _FAR_M,
        )
        # Forward scatter: a blur that grows with distance (blend toward a blurred copy).
        blurred = cv2.GaussianBlur(direct, (0, 0), 1.2 * s * _scale_px(ctx.camera))
        veil = np.asarray(self.backscatter, dtype=np.float64) * min(s, 2.0)
        img = kernels.underwater_scatter(direct, blurred, render.range_m, spot, float(beta[1]), veil, s, _FAR_M)
        img = self._marine_snow(img, ctx, s)
        # Low light: the sensor sees less, gain brings it back partly (noise grows).
        return _sensor_noise(img, ctx.rng, 0.003 * s, 0.008 * s, 1.0 / (1.0 + 0.7 * w), 1.0 + 0.35 * w)

    def _marine_snow(self, img: F32, ctx: FrameContext, s: float) -> F32:
        h, w = img.shape[:2]
        count = int(ctx.rng.poisson(self.snow_per_frame * s * (h * w) / (640 * 480)))
        if count == 0:
            return img
        scale = _scale_px(ctx.camera)
        layers = [np.zeros((h, w), np.float32) for _ in range(2)]
        xs = ctx.rng.uniform(0, w, count)
        ys = ctx.rng.uniform(0, h, count)
        near = ctx.rng.random(count) < 0.15  # close, out of focus, big and soft
        radius = np.where(near, ctx.rng.uniform(2.0, 5.0, count), ctx.rng.uniform(0.6, 1.6, count)) * scale
        bright = np.where(near, ctx.rng.uniform(0.15, 0.35, count), ctx.rng.uniform(0.3, 0.9, count))
        for x, y, rad, b, n in zip(xs, ys, radius, bright, near, strict=True):
            cv2.circle(layers[int(n)], (int(x * 16), int(y * 16)), max(int(rad * 16), 8), float(b), -1, cv2.LINE_AA, 4)
        snow = cv2.GaussianBlur(layers[0], (0, 0), 0.6 * scale) + cv2.GaussianBlur(layers[1], (0, 0), 2.5 * scale)
        tint = np.array([0.8, 0.95, 1.0], dtype=np.float32)
        return np.asarray(img + snow[:, :, None] * tint, dtype=np.float32)


@dataclass(frozen=True)
class Planetary:
    """Dust haze toward an airlight, at ``haze_per_m`` (1/m) at strength 1."""

    haze_per_m: float = 0.22
    airlight: tuple[float, float, float] = (0.42, 0.30, 0.22)
    exposure: float = 1.25

    def apply(self, render: RenderOutput, ctx: FrameContext, strength: float) -> F32:
        s = float(strength)
        img = render.radiance * np.float32(self.exposure)
        if s <= 0:
            return img
        r = _finite_range(render)[:, :, None]
        trans = np.exp(-self.haze_per_m * s * r)
        img = img * trans + np.asarray(self.airlight, dtype=np.float32) * (1.0 - trans)
        img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 0.5 * s * _scale_px(ctx.camera))
        return _sensor_noise(img, ctx.rng, 0.0015 * s, 0.004 * s)


@dataclass(frozen=True)
class Indoor:
    """Dim warehouse: exposure ``exposure_s`` at strength 1 (motion blur), dim warm light."""

    exposure_s: float = 0.03
    taps: int = 12

    def apply(self, render: RenderOutput, ctx: FrameContext, strength: float) -> F32:
        s = float(strength)
        img = render.radiance
        if s <= 0:
            return img
        w = min(s, 1.0)
        img = self._motion_blur(img, render, ctx, self.exposure_s * s)
        h, wd = img.shape[:2]
        yy, xx = np.mgrid[0:h, 0:wd].astype(np.float32)
        rho2 = ((xx - ctx.camera.cx) / (0.5 * wd)) ** 2 + ((yy - ctx.camera.cy) / (0.5 * wd)) ** 2
        vignette = (1.0 - 0.3 * w * rho2).clip(0.2, 1.0)
        warm = (1 - w) + w * np.array([1.0, 0.86, 0.66], dtype=np.float32)
        img = img * (vignette[:, :, None] * warm * np.float32(1.0 / (1.0 + 3.0 * w)))
        return _sensor_noise(img.astype(np.float32), ctx.rng, 0.003 * s, 0.006 * s, 1.0, 1.0 + 1.4 * w)

    def _motion_blur(self, img: F32, render: RenderOutput, ctx: FrameContext, exposure: float) -> F32:
        """Average of the image seen over the exposure, centred on the frame's time.

        The point seen at pixel p moves to q_dt = project(pose(dt), X(p)); the image at dt is
        sampled at p - (q_dt - p) (first order), at enough times across the exposure that
        consecutive samples are about a pixel apart (at most ``taps``); between the exposure's
        two ends the displacement is taken as linear in time.
        """
        if exposure <= 0:
            return img
        cam = ctx.camera
        h, w = img.shape[:2]
        uu, vv = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        image_flow: Any = _k.image_flow

        def flow(dt: float) -> tuple[F32, F32]:
            cam_from_world = ctx.pose_at(dt).inverse()
            fu, fv = image_flow(
                render.points, render.hit, cam_from_world.rotation, cam_from_world.translation,
                cam.fx, cam.fy, cam.cx, cam.cy,
            )
            return np.asarray(fu), np.asarray(fv)

        # The exposure is short: the flow is linear in time between its two ends.
        fu1, fv1 = flow(0.5 * exposure)
        fu0, fv0 = flow(-0.5 * exposure)
        streak = float(np.sqrt((fu1 - fu0) ** 2 + (fv1 - fv0) ** 2).max())  # pixels
        taps = int(np.clip(np.ceil(streak) + 1, 2, self.taps))
        acc = np.zeros_like(img)
        for a in np.linspace(0.0, 1.0, taps, dtype=np.float32):
            fu = fu0 + a * (fu1 - fu0)
            fv = fv0 + a * (fv1 - fv0)
            acc += cv2.remap(img, uu - fu, vv - fv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        return np.asarray(acc / np.float32(taps), dtype=np.float32)


@dataclass(frozen=True)
class Environment:
    """An environment: its site (terrain builder key), its model and default strength."""

    name: str
    description: str
    terrain: str
    model: EnvironmentModel
    default_strength: float = 1.0
    sky_rgb: tuple[float, float, float] = (0.0, 0.0, 0.0)


#: environment name -> Environment. Explicit mapping, no discovery.
ENVIRONMENTS: dict[str, Environment] = {
    "underwater": Environment(
        "underwater",
        "seafloor with ripples, rocks and slabs; turbid water, lamp, marine snow",
        "underwater",
        Underwater(),
    ),
    "planetary": Environment(
        "planetary",
        "regolith with dunes, craters and rocks; low sun, hard shadows, dust haze",
        "planetary",
        Planetary(),
    ),
    "indoor": Environment(
        "indoor",
        "warehouse floor with tiles, tape, rugs and boxes; dim light, motion blur",
        "indoor",
        Indoor(),
    ),
    "clear": Environment(
        "clear", "the seafloor site without a medium: sensor noise only", "clear", Clear()
    ),
}


_SRGB_LUT_SIZE = 4096


def _srgb_lut(size: int) -> np.ndarray:
    x = np.linspace(0.0, 1.0, size)
    encoded = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.asarray(np.clip(np.round(255.0 * encoded), 0, 255), dtype=np.uint8)


_SRGB_LUT = _srgb_lut(_SRGB_LUT_SIZE)


def srgb8_from_linear(img: F32) -> np.ndarray:
    """Linear RGB (H, W, 3) in 0..1 -> sRGB uint8 (clipped)."""
    idx = np.clip(img * np.float32(_SRGB_LUT_SIZE - 1) + 0.5, 0, _SRGB_LUT_SIZE - 1).astype(np.intp)
    return np.asarray(_SRGB_LUT[idx], dtype=np.uint8)
