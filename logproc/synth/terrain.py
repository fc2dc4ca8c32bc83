"""Sites per environment: the builder registry (``TERRAINS``) and ``build_scene``, which bakes
the static light (normals, shadows) and optional photo textures onto a builder's layers.

The builders live in ``sites_outdoor`` and ``sites_indoor``; each makes the hard cases of its
environment while keeping multi-scale detail that learned features can match between passes:
repetitive patterns (sand ripples, floor tiles), low-texture areas (sand, regolith) and sparse
distinct objects (rocks, pebbles, boxes, labels). Objects are placed in world metres, so the
geometry (height grid, ~1 cm) and the albedo (texel grid, about one camera pixel) agree.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from logproc.errors import SynthError
from logproc.synth.scene import F32, F64, GridSpec, HeightField, Scene, TexturePyramid
from logproc.synth.site_layers import (
    Lighting,
    SiteContext,
    TerrainBuilder,
    linear_from_srgb,
    resample,
)
from logproc.synth.sites_indoor import hall, indoor, tiles
from logproc.synth.sites_outdoor import clear, plain, planetary, rubble, underwater

#: environment name -> terrain builder. Explicit mapping, no discovery.
TERRAINS: dict[str, TerrainBuilder] = {
    "underwater": underwater,
    "planetary": planetary,
    "indoor": indoor,
    "clear": clear,
    "tiles": tiles,
    "hall": hall,
    "rubble": rubble,
    "plain": plain,
}


def _normals(heights: F64, cell: float) -> F32:
    """Smooth unit normals (rows, cols, 3) of a height grid (Gaussian-smoothed gradient)."""
    h = cv2.GaussianBlur(heights.astype(np.float32), (0, 0), 1.0)
    gy, gx = np.gradient(h, cell)
    n = np.stack([-gx, -gy, np.ones_like(gx)], axis=2)
    return np.asarray(n / np.linalg.norm(n, axis=2, keepdims=True), dtype=np.float32)


def _shadows(heights: F64, grid: GridSpec, light: Lighting) -> F32:
    """Hard shadows (rows, cols): 1 where the sun is hidden by terrain toward it."""
    elev = np.radians(light.sun_elevation_deg)
    az = np.radians(light.sun_azimuth_deg)
    h = heights.astype(np.float32)
    span = float(h.max() - h.min())
    step_cells = 1.5
    reach = span / np.tan(elev)
    steps = int(np.ceil(reach / (step_cells * grid.cell)))
    shadow = np.zeros(grid.shape, dtype=np.float32)
    for k in range(1, steps + 1):
        dist = k * step_cells
        shift = np.array([[1.0, 0.0, dist * np.cos(az)], [0.0, 1.0, dist * np.sin(az)]])
        ahead = cv2.warpAffine(h, shift, (grid.shape[1], grid.shape[0]), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        rise = np.float32(dist * grid.cell * np.tan(elev))
        np.maximum(shadow, np.clip((ahead - h - rise) / 0.004, 0.0, 1.0), out=shadow)
    return shadow


def _static_light(normals: F32, shadow: F32 | None, light: Lighting) -> F32:
    elev = np.radians(light.sun_elevation_deg)
    az = np.radians(light.sun_azimuth_deg)
    sun = np.array([np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az), np.sin(elev)], dtype=np.float32)
    lambert = np.clip(normals @ sun, 0.0, None)
    if shadow is not None:
        lambert = lambert * (1.0 - shadow)
    sky = light.ambient * (0.6 + 0.4 * normals[:, :, 2])
    return np.asarray(sky + light.sun * lambert, dtype=np.float32)


def rectify_oblique(img: np.ndarray, hfov_deg: float, pitch_deg: float) -> np.ndarray:
    """Top view of the ground in a photo taken ``pitch_deg`` below the horizon (pinhole,
    ``hfov_deg`` wide, principal point centred, no roll): the ground from the bottom row to
    the centre row, as wide as the bottom row's central 85 %, at the bottom row's resolution;
    forward is up. Lens distortion is ignored."""
    h, w = img.shape[:2]
    f = (w / 2.0) / np.tan(np.radians(hfov_deg) / 2.0)
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    th = np.radians(pitch_deg)
    ct, st = np.cos(th), np.sin(th)
    y_near = (h - 1 - cy) / f  # camera height 1: ground units are camera heights
    t_near = 1.0 / (st + y_near * ct)
    near = (ct - y_near * st) * t_near
    far = ct / st  # the centre row
    res = t_near * np.sqrt(1.0 + y_near**2) / f  # ground units per pixel at the bottom row
    half_w = 0.85 * (w / 2.0 / f) * t_near
    cols = max(int(2 * half_w / res), 8)
    rows = max(int((far - near) / res), 8)
    gx = (np.arange(cols) - (cols - 1) / 2.0) * res
    gy = far - np.arange(rows) * res
    yn = (ct - gy * st) / (gy * ct + st)  # normalised image y of ground distance gy
    t = 1.0 / (st + yn * ct)
    map_x = (cx + f * gx[None, :] / t[:, None]).astype(np.float32)
    map_y = np.broadcast_to((cy + f * yn)[:, None], (rows, cols)).astype(np.float32)
    return np.asarray(cv2.remap(img, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT))


def _read_photo(
    path: Path, crop: tuple[float, float, float, float] | None, oblique: tuple[float, float] | None = None
) -> F32:
    """A photo as linear RGB (rows, cols, 3): rectified to a top view when ``oblique``
    (hfov_deg, pitch_deg) is given, then cut to ``crop`` (x0, y0, x1, y1 as fractions)."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise SynthError(
            "cannot read the texture image", path=path, hint="give a PNG or JPEG photo (--texture)"
        )
    if oblique is not None:
        img = rectify_oblique(img, *oblique)
    if crop is not None:
        ih, iw = img.shape[:2]
        x0, y0, x1, y1 = crop
        img = img[round(y0 * ih) : max(round(y1 * ih), round(y0 * ih) + 1),
                  round(x0 * iw) : max(round(x1 * iw), round(x0 * iw) + 1)]
    return np.asarray(linear_from_srgb(img[:, :, ::-1].astype(np.float32) / 255.0), dtype=np.float32)


def _photo_albedo(
    path: Path, grid: GridSpec, crop: tuple[float, float, float, float] | None = None,
    oblique: tuple[float, float] | None = None,
) -> F32:
    """A user photo as albedo, scaled to cover the texel grid (aspect kept, centre crop)."""
    img = _read_photo(path, crop, oblique)
    rows, cols = grid.shape
    ih, iw = img.shape[:2]
    scale = max(rows / ih, cols / iw)
    rw, rh = max(cols, round(iw * scale)), max(rows, round(ih * scale))
    big = np.asarray(cv2.resize(img, (rw, rh), interpolation=cv2.INTER_CUBIC if scale > 1 else cv2.INTER_AREA), dtype=np.float32)
    r0, c0 = (rh - rows) // 2, (rw - cols) // 2
    return np.ascontiguousarray(np.clip(big[r0 : r0 + rows, c0 : c0 + cols], 0.0, 1.0), dtype=np.float32)


def _photo_mosaic(
    paths: Sequence[Path],
    grid: GridSpec,
    m_per_px: float | None,
    crop: tuple[float, float, float, float] | None,
    oblique: tuple[float, float] | None,
    rng: np.random.Generator,
) -> F32:
    """Photos laid edge to edge over the texel grid at ``m_per_px`` metres per photo pixel
    (None: a photo spans a third of the site's width), each patch a seeded choice of photo,
    flipped at random; neighbours overlap by a narrow feathered seam."""
    photos = [_read_photo(p, crop, oblique) for p in paths]
    rows, cols = grid.shape
    if m_per_px is None:
        m_per_px = cols * grid.cell / 3.0 / max(ph.shape[1] for ph in photos)
    scale = m_per_px / grid.cell
    patches = []
    for ph in photos:
        size = (max(round(ph.shape[1] * scale), 8), max(round(ph.shape[0] * scale), 8))
        interp = cv2.INTER_CUBIC if scale > 1 else cv2.INTER_AREA
        patches.append(np.asarray(cv2.resize(ph, size, interpolation=interp), dtype=np.float32))
    ph_rows = min(p.shape[0] for p in patches)
    ph_cols = min(p.shape[1] for p in patches)
    feather = max(4, int(0.04 * min(ph_rows, ph_cols)))
    step_r, step_c = ph_rows - feather, ph_cols - feather
    ramp_r = np.minimum(np.minimum(np.arange(ph_rows) + 1, ph_rows - np.arange(ph_rows)) / feather, 1.0)
    ramp_c = np.minimum(np.minimum(np.arange(ph_cols) + 1, ph_cols - np.arange(ph_cols)) / feather, 1.0)
    weight = np.asarray(ramp_r[:, None] * ramp_c[None, :], dtype=np.float32)
    acc = np.zeros((rows, cols, 3), dtype=np.float32)
    wsum = np.zeros((rows, cols), dtype=np.float32)
    for r0 in range(-feather, rows, step_r):
        for c0 in range(-feather, cols, step_c):
            patch = patches[int(rng.integers(len(patches)))][:ph_rows, :ph_cols]
            if rng.random() < 0.5:
                patch = patch[::-1]
            if rng.random() < 0.5:
                patch = patch[:, ::-1]
            rs0, cs0 = max(r0, 0), max(c0, 0)
            rs1, cs1 = min(r0 + ph_rows, rows), min(c0 + ph_cols, cols)
            pr, pc = slice(rs0 - r0, rs1 - r0), slice(cs0 - c0, cs1 - c0)
            w = weight[pr, pc]
            acc[rs0:rs1, cs0:cs1] += patch[pr, pc] * w[:, :, None]
            wsum[rs0:rs1, cs0:cs1] += w
    return np.asarray(np.clip(acc / np.maximum(wsum, 1e-6)[:, :, None], 0.0, 1.0), dtype=np.float32)


def build_scene(
    env: str,
    bounds_xy: tuple[float, float, float, float],
    survey_xy: tuple[float, float, float, float],
    *,
    texel_m: float,
    seed: int,
    cell_m: float = 0.01,
    texture: Path | Sequence[Path] | None = None,
    texture_m_per_px: float | None = None,
    texture_crop: tuple[float, float, float, float] | None = None,
    texture_oblique: tuple[float, float] | None = None,
    relief: float = 1.0,
    boulders: float = 0.0,
) -> Scene:
    """The site of ``env`` (a terrain builder's name) over ``bounds_xy`` (xmin, ymin, xmax, ymax), seeded.

    ``texel_m`` is the albedo spacing (about the smallest pixel footprint), ``cell_m`` the
    height grid spacing. ``texture`` replaces the procedural albedo with a photo (stretched
    over the site) or with a mosaic of photos (several, or ``texture_m_per_px`` given), each
    rectified to a top view first when ``texture_oblique`` (photo hfov_deg, pitch_deg below
    the horizon) says they were taken obliquely, then cut to ``texture_crop``. ``relief`` scales the large-scale relief, ``boulders`` adds
    big rocks per m^2 (builders that have rocks).
    """
    if env not in TERRAINS:
        raise SynthError(f"unknown environment {env!r}", hint=f"use one of {', '.join(TERRAINS)}")
    hg = GridSpec.covering(bounds_xy, cell_m)
    tg = GridSpec.covering(bounds_xy, texel_m)
    if tg.shape[0] * tg.shape[1] > 40_000_000:
        raise SynthError(
            f"texture grid {tg.shape} too large", hint="use fewer frames or a smaller --size"
        )
    rng = np.random.default_rng([seed, 0x5CE7E])
    layers = TERRAINS[env](SiteContext(hg, tg, survey_xy, rng, relief=relief, boulders=boulders))
    photos = [texture] if isinstance(texture, Path) else list(texture or [])
    if not photos:
        albedo = layers.albedo
    elif len(photos) == 1 and texture_m_per_px is None:
        albedo = _photo_albedo(photos[0], tg, texture_crop, texture_oblique)
    else:
        albedo = _photo_mosaic(
            photos, tg, texture_m_per_px, texture_crop, texture_oblique, np.random.default_rng([seed, 0x9407])
        )
    normals = _normals(layers.heights, hg.cell)
    shadow = _shadows(layers.heights, hg, layers.lighting) if layers.lighting.shadows else None
    n_t = np.stack([resample(normals[:, :, c], hg, tg) for c in range(3)], axis=2)
    n_t /= np.linalg.norm(n_t, axis=2, keepdims=True)
    shadow_t = resample(shadow, hg, tg) if shadow is not None else None
    light = _static_light(n_t, shadow_t, layers.lighting)
    if layers.light_pattern is not None:
        light = light * layers.light_pattern
    channels = np.concatenate([albedo, light[:, :, None]], axis=2)
    info = dict(layers.info or {})
    info["lighting"] = {
        "sun_elevation_deg": layers.lighting.sun_elevation_deg,
        "sun_azimuth_deg": layers.lighting.sun_azimuth_deg,
        "shadows": layers.lighting.shadows,
    }
    info["texture"] = ("photo" if len(photos) == 1 and texture_m_per_px is None else "photo mosaic") if photos else "procedural"
    info["relief"] = relief
    info["boulders_per_m2"] = boulders
    return Scene(
        env=env,
        height=HeightField(hg, layers.heights),
        texture=TexturePyramid(tg, channels),
        normals=normals,
        info=info,
    )


__all__ = ["TERRAINS", "build_scene", "rectify_oblique"]
