"""Procedural sites per environment: height fields, albedo textures and baked static light.

Each builder makes the hard cases of its environment while keeping multi-scale detail that
learned features can match between passes: repetitive patterns (sand ripples, floor tiles),
low-texture areas (sand, regolith) and sparse distinct objects (rocks, pebbles, boxes,
labels). Objects are placed in world metres, so the geometry (height grid, ~1 cm) and the
albedo (texel grid, about one camera pixel) agree.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from logproc.errors import SynthError
from logproc.synth.noise import fbm, smoothstep, value_noise, window
from logproc.synth.scene import F32, F64, GridSpec, HeightField, Scene, TexturePyramid


@dataclass(frozen=True)
class Lighting:
    """Static light baked into the texture: sun (or diffuse sky) + ambient, with shadows."""

    sun_elevation_deg: float
    sun_azimuth_deg: float
    sun: float
    ambient: float
    shadows: bool


@dataclass
class Layers:
    """What a terrain builder returns: heights on the height grid, albedo on the texel grid."""

    heights: F64  # (rows, cols) on the height grid
    albedo: F32  # (rows, cols, 3) linear RGB on the texel grid
    lighting: Lighting
    light_pattern: F32 | None = None  # (rows, cols) multiplier on the texel grid (indoor lamps)
    info: dict[str, Any] | None = None


@dataclass(frozen=True)
class SiteContext:
    """Inputs of a terrain builder."""

    height_grid: GridSpec
    texel_grid: GridSpec
    survey_xy: tuple[float, float, float, float]  # the area the passes look at
    rng: np.random.Generator
    relief: float = 1.0  # scale of the large-scale relief (dunes, seafloor swell, mounds)
    boulders: float = 0.0  # big rocks (0.2-0.55 m radius) per m^2, on top of the usual rocks


TerrainBuilder = Callable[[SiteContext], Layers]


def linear_from_srgb(rgb: Any) -> Any:
    """sRGB-encoded values (0..1) -> linear light."""
    c = np.asarray(rgb, dtype=np.float32)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def _resample(src: F64 | F32, src_grid: GridSpec, dst_grid: GridSpec) -> F32:
    """Bilinear resampling of a field between node grids (the height field's own interpolant)."""
    x, y = dst_grid.node_xy()
    map_x = ((x - src_grid.origin_xy[0]) / src_grid.cell).astype(np.float32)
    map_y = ((y - src_grid.origin_xy[1]) / src_grid.cell).astype(np.float32)
    map_x = np.broadcast_to(map_x, dst_grid.shape).copy()
    map_y = np.broadcast_to(map_y, dst_grid.shape).copy()
    out = cv2.remap(
        np.asarray(src, dtype=np.float32), map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    return np.asarray(out, dtype=np.float32)


def _cells(grid: GridSpec, metres: float) -> float:
    return metres / grid.cell


def _uniform_points(
    rng: np.random.Generator, bounds: tuple[float, float, float, float], density: float
) -> F64:
    xmin, ymin, xmax, ymax = bounds
    count = int(rng.poisson(max(density * (xmax - xmin) * (ymax - ymin), 0.0)))
    return np.stack([rng.uniform(xmin, xmax, count), rng.uniform(ymin, ymax, count)], axis=1)


# --- shapes on grids -----------------------------------------------------------------------


@dataclass(frozen=True)
class Blob:
    """An elliptical bump (rock, crater rim, pebble): centre (m), radii (m), angle, height (m)."""

    x: float
    y: float
    ra: float
    rb: float
    angle: float
    height: float
    sharpness: float = 3.0


def _blob_field(grid: GridSpec, blobs: list[Blob], lumps: F32 | None) -> F32:
    """Union (max) of blob profiles ``h exp(-d^p)`` on the grid, ``d`` the elliptical radius
    warped by ``lumps`` (a noise field of the grid's shape) so rocks are irregular."""
    out = np.zeros(grid.shape, dtype=np.float32)
    x0, y0 = grid.origin_xy
    for b in blobs:
        rr = max(b.ra, b.rb) * 1.8
        win = window(((b.y - y0) / grid.cell, (b.x - x0) / grid.cell), rr / grid.cell, grid.shape)
        if win is None:
            continue
        rs, cs, dr, dc = win
        dy, dx = dr * grid.cell, dc * grid.cell
        ca, sa = np.cos(b.angle), np.sin(b.angle)
        u = (dx * ca + dy * sa) / b.ra
        v = (-dx * sa + dy * ca) / b.rb
        d = np.sqrt(u * u + v * v)
        if lumps is not None:  # clipped: a deep noise trough must not turn the radius negative
            d = d * np.maximum(1.0 + 0.18 * lumps[rs, cs], 0.1)
        prof = (b.height * np.exp(-(d**b.sharpness))).astype(np.float32)
        np.maximum(out[rs, cs], prof, out=out[rs, cs])
    return out


def _splat_discs(
    albedo: F32,
    grid: GridSpec,
    centres: F64,
    radii: F64,
    colours: F32,
    rng: np.random.Generator,
) -> None:
    """Paint soft elliptical discs (pebbles, shells, spots) into ``albedo`` in place."""
    x0, y0 = grid.origin_xy
    for (x, y), r, col in zip(centres, radii, colours, strict=True):
        win = window(((y - y0) / grid.cell, (x - x0) / grid.cell), 1.6 * r / grid.cell, grid.shape)
        if win is None:
            continue
        rs, cs, dr, dc = win
        ang = rng.uniform(0, np.pi)
        ecc = rng.uniform(0.5, 1.0)
        dx, dy = dc * grid.cell, dr * grid.cell
        u = (dx * np.cos(ang) + dy * np.sin(ang)) / r
        v = (-dx * np.sin(ang) + dy * np.cos(ang)) / (r * ecc)
        d2 = (u * u + v * v).astype(np.float32)
        alpha = np.clip(1.4 - d2, 0.0, 1.0)[:, :, None]
        shade = (1.0 - 0.25 * d2).clip(0.6, 1.0)[:, :, None]  # darker rim: reads as rounded
        patch = albedo[rs, cs]
        patch[:] = patch * (1 - alpha) + (col[None, None, :] * shade) * alpha


def _tile_pattern(
    x: F64, y: F64, size: float, grout: float, angle: float, rng: np.random.Generator
) -> tuple[F32, F32]:
    """Square tiles: grout mask (1 on grout lines) and a per-tile random value in [-1, 1]."""
    ca, sa = np.cos(angle), np.sin(angle)
    u = (x * ca + y * sa) / size
    v = (-x * sa + y * ca) / size
    fu = u - np.floor(u)
    fv = v - np.floor(v)
    g = grout / size
    edge = np.minimum(np.minimum(fu, 1 - fu), np.minimum(fv, 1 - fv))
    mask = (1.0 - smoothstep(0.3 * g, g, edge.astype(np.float32))).astype(np.float32)
    table = rng.uniform(-1, 1, 4096).astype(np.float32)
    key = (np.floor(u).astype(np.int64) * 73856093) ^ (np.floor(v).astype(np.int64) * 19349663)
    return mask, table[key % 4096]


def _speckles(shape: tuple[int, int], cell: float, rng: np.random.Generator, contrast: float) -> F32:
    """A multiplier around 1 with sparse bright and dark specks (shell grit, dark grains)."""
    n = value_noise(shape, cell, rng)
    bright = smoothstep(1.8, 2.6, n)
    dark = smoothstep(1.8, 2.6, -n)
    return np.asarray(1.0 + contrast * (bright - dark), dtype=np.float32)


# --- environments ---------------------------------------------------------------------------


def _ripples(
    grid: GridSpec, rng: np.random.Generator, wavelength: float, amplitude: float, coverage: float
) -> F32:
    """Wind/current ripples: warped asymmetric sinusoid, present where a coarse mask is high."""
    x, y = grid.node_xy()
    ang = rng.uniform(0, np.pi)
    warp = fbm(grid.shape, _cells(grid, 1.2), rng, octaves=3)
    phase = 2 * np.pi * (x * np.cos(ang) + y * np.sin(ang)) / wavelength + 1.6 * warp
    wave = (np.sin(phase) + 0.3 * np.sin(2 * phase + 0.7)).astype(np.float32)
    mask = smoothstep(-0.3 + (1 - coverage), 0.6 + (1 - coverage), fbm(grid.shape, _cells(grid, 2.5), rng, octaves=2))
    return np.asarray(amplitude * wave * mask, dtype=np.float32)


def _rocks(
    rng: np.random.Generator,
    bounds: tuple[float, float, float, float],
    density: float,
    radius: tuple[float, float],
    aspect: tuple[float, float],
) -> list[Blob]:
    pts = _uniform_points(rng, bounds, density)
    blobs = []
    for x, y in pts:
        r = float(np.exp(rng.uniform(np.log(radius[0]), np.log(radius[1]))))
        blobs.append(
            Blob(
                float(x), float(y), r, r * rng.uniform(0.55, 1.0), rng.uniform(0, np.pi),
                r * rng.uniform(*aspect), sharpness=rng.uniform(2.2, 3.5),
            )
        )
    return blobs


def _boulders(rng: np.random.Generator, bounds: tuple[float, float, float, float], density: float) -> list[Blob]:
    """Big rocks (radius 0.2-0.55 m, up to ~0.45 m high); none (and no draws) at density 0."""
    if density <= 0:
        return []
    return _rocks(rng, bounds, density=density, radius=(0.2, 0.55), aspect=(0.45, 0.85))


def underwater(ctx: SiteContext) -> Layers:
    """Seafloor: sand (low texture) with ripples (repetitive), silt/algae patches, shells and
    pebbles (multi-scale detail), scattered rocks and a patch of concrete slabs."""
    rng, hg, tg = ctx.rng, ctx.height_grid, ctx.texel_grid
    bounds = hg.bounds_xy
    base = 0.08 * ctx.relief * fbm(hg.shape, _cells(hg, 2.5), rng, octaves=4)
    ripples = _ripples(hg, rng, wavelength=rng.uniform(0.08, 0.12), amplitude=0.008, coverage=0.6)
    blobs = _rocks(rng, bounds, density=0.35, radius=(0.06, 0.32), aspect=(0.35, 0.7))
    blobs += _boulders(rng, bounds, ctx.boulders)
    lumps = fbm(hg.shape, _cells(hg, 0.06), rng, octaves=3)
    rocks = _blob_field(hg, blobs, lumps)
    heights = (base + ripples + rocks).astype(np.float64)

    shape = tg.shape
    sand = linear_from_srgb([0.78, 0.74, 0.62])
    silt = linear_from_srgb([0.50, 0.52, 0.38])
    rock_col = linear_from_srgb([0.45, 0.42, 0.38])
    # Sand: low contrast at every scale, grit specks, darker debris in the ripple troughs.
    m_sand = 1.0 + 0.05 * fbm(shape, _cells(tg, 0.05), rng, octaves=4)
    m_sand += 0.08 * fbm(shape, _cells(tg, 0.4), rng, octaves=3)
    m_sand += 0.07 * fbm(shape, _cells(tg, 0.012), rng, octaves=2)
    m_sand *= _speckles(shape, _cells(tg, 0.006), rng, 0.25)
    m_sand *= 1.0 - 12.0 * np.clip(-_resample(ripples, hg, tg), 0, None)
    # Silt / weed patches: darker, greener, more textured.
    patch = smoothstep(0.2, 0.9, fbm(shape, _cells(tg, 1.5), rng, octaves=3))
    m_silt = (1.0 + 0.3 * fbm(shape, _cells(tg, 0.03), rng, octaves=4)) * patch
    m_sand *= 1.0 - patch
    del patch
    albedo = m_sand[:, :, None] * sand + m_silt[:, :, None] * silt
    del m_sand, m_silt
    # Concrete slabs: a man-made, repetitive patch inside the surveyed area.
    sx0, sy0, sx1, sy1 = ctx.survey_xy
    cx, cy = rng.uniform(sx0, sx1), rng.uniform(sy0, sy1)
    half = 0.22 * min(sx1 - sx0, sy1 - sy0) + 0.3
    ang = rng.uniform(0, np.pi / 2)
    loc = _local(tg, cx, cy, half * np.sqrt(2) + 0.05)
    if loc is not None:
        rs, cs, lx, ly = loc
        grout, jitter = _tile_pattern(lx - cx, ly - cy, 0.3, 0.02, ang, rng)
        ca, sa = np.cos(ang), np.sin(ang)
        du = np.abs((lx - cx) * ca + (ly - cy) * sa)
        dv = np.abs(-(lx - cx) * sa + (ly - cy) * ca)
        inside = 1.0 - smoothstep(half - 0.02, half + 0.02, np.maximum(du, dv).astype(np.float32))
        wear = fbm(inside.shape, _cells(tg, 0.05), rng, octaves=4)
        slab = (1.0 + 0.08 * jitter + 0.12 * wear) * (1.0 - 0.55 * grout)
        _blend(albedo, rs, cs, inside, slab[:, :, None] * linear_from_srgb([0.62, 0.62, 0.58]))
    # Rocks: darker, mottled, with encrusting spots.
    for blob in blobs:
        loc = _local(tg, blob.x, blob.y, 1.8 * max(blob.ra, blob.rb))
        if loc is None:
            continue
        rs, cs, lx, ly = loc
        sub = GridSpec((float(lx[0, 0]), float(ly[0, 0])), tg.cell, (ly.shape[0], lx.shape[1]))
        mask = smoothstep(0.004, 0.02, _resample(rocks, hg, sub))
        mottle = (1.0 + 0.35 * fbm(sub.shape, _cells(tg, 0.05), rng, octaves=4)) * (
            1.0 + 0.12 * fbm(sub.shape, _cells(tg, 0.2), rng, octaves=2)
        )
        _blend(albedo, rs, cs, mask, mottle[:, :, None] * rock_col)
    # Shells, pebbles and weed tufts: sparse, distinct, many scales.
    sb = ctx.texel_grid.bounds_xy
    pts = _uniform_points(rng, sb, density=45.0)
    radii = np.exp(rng.uniform(np.log(0.006), np.log(0.03), len(pts)))
    palette = linear_from_srgb(
        [[0.95, 0.93, 0.88], [0.25, 0.22, 0.2], [0.85, 0.55, 0.35], [0.35, 0.45, 0.25], [0.6, 0.6, 0.65]]
    )
    cols = palette[rng.integers(0, len(palette), len(pts))] * rng.uniform(0.8, 1.1, (len(pts), 1)).astype(np.float32)
    _splat_discs(albedo, tg, pts, radii, cols.astype(np.float32), rng)
    np.clip(albedo, 0.0, 1.0, out=albedo)
    return Layers(
        heights=heights,
        albedo=albedo.astype(np.float32, copy=False),
        lighting=Lighting(75.0, rng.uniform(0, 360), sun=0.55, ambient=0.45, shadows=False),
        info={"rocks": len(blobs), "pebbles": len(pts), "slab_patch_xy": [float(cx), float(cy), float(half)]},
    )


def planetary(ctx: SiteContext) -> Layers:
    """Desert/regolith: dunes and ripples (repetitive), low-contrast dust (low texture), craters,
    rocks with hard shadows from a low sun."""
    rng, hg, tg = ctx.rng, ctx.height_grid, ctx.texel_grid
    bounds = hg.bounds_xy
    base = 0.05 * ctx.relief * fbm(hg.shape, _cells(hg, 3.0), rng, octaves=3)
    dunes = _ripples(hg, rng, wavelength=rng.uniform(1.4, 2.2), amplitude=0.09 * ctx.relief, coverage=0.9)
    ripples = _ripples(hg, rng, wavelength=rng.uniform(0.1, 0.15), amplitude=0.006, coverage=0.5)
    # Craters: a bowl with a raised rim.
    craters = np.zeros(hg.shape, dtype=np.float32)
    crater_pts = _uniform_points(rng, bounds, density=0.04)
    for cx, cy in crater_pts:
        r = rng.uniform(0.25, 0.8)
        win = window(((cy - hg.origin_xy[1]) / hg.cell, (cx - hg.origin_xy[0]) / hg.cell), 2.0 * r / hg.cell, hg.shape)
        if win is None:
            continue
        rs, cs, dr, dc = win
        d = np.sqrt((dr * hg.cell) ** 2 + (dc * hg.cell) ** 2) / r
        prof = -0.18 * r * np.exp(-((d / 0.7) ** 2) * 2) + 0.06 * r * np.exp(-(((d - 1.0) / 0.25) ** 2))
        craters[rs, cs] += prof.astype(np.float32)
    blobs = _rocks(rng, bounds, density=1.4, radius=(0.025, 0.22), aspect=(0.3, 0.7))
    blobs += _boulders(rng, bounds, ctx.boulders)
    lumps = fbm(hg.shape, _cells(hg, 0.05), rng, octaves=3)
    rocks = _blob_field(hg, blobs, lumps)
    heights = (base + dunes + ripples + craters + rocks).astype(np.float64)

    rocks_t = _resample(rocks, hg, tg)
    craters_t = _resample(craters, hg, tg)
    shape = tg.shape
    dust = linear_from_srgb([0.74, 0.52, 0.36])
    albedo = dust[None, None, :] * (
        1.0 + 0.04 * fbm(shape, _cells(tg, 0.05), rng, octaves=4) + 0.08 * fbm(shape, _cells(tg, 1.0), rng, octaves=3)
    )[:, :, None]
    albedo *= _speckles(shape, _cells(tg, 0.008), rng, 0.3)[:, :, None]
    ejecta = np.clip(craters_t / 0.02, 0, 1)[:, :, None]
    albedo = albedo * (1.0 + 0.12 * ejecta)
    rock_mask = smoothstep(0.004, 0.015, rocks_t)[:, :, None]
    rock_alb = linear_from_srgb([0.42, 0.32, 0.26])[None, None, :] * (
        1.0 + 0.3 * fbm(shape, _cells(tg, 0.04), rng, octaves=4)
    )[:, :, None]
    albedo = albedo * (1 - rock_mask) + rock_alb * rock_mask
    pts = _uniform_points(rng, tg.bounds_xy, density=25.0)
    radii = np.exp(rng.uniform(np.log(0.005), np.log(0.02), len(pts)))
    palette = linear_from_srgb([[0.35, 0.26, 0.2], [0.55, 0.4, 0.3], [0.85, 0.7, 0.55]])
    cols = palette[rng.integers(0, len(palette), len(pts))]
    _splat_discs(albedo, tg, pts, radii, cols.astype(np.float32), rng)
    return Layers(
        heights=heights,
        albedo=np.clip(albedo, 0.0, 1.0).astype(np.float32),
        lighting=Lighting(rng.uniform(20, 28), rng.uniform(0, 360), sun=1.0, ambient=0.18, shadows=True),
        info={"rocks": len(blobs), "craters": len(crater_pts), "pebbles": len(pts)},
    )


def _box_field(grid: GridSpec, boxes: list[tuple[float, float, float, float, float, float]]) -> F32:
    """Rounded boxes (x, y, half_w, half_l, angle, height): smooth 3 cm edges."""
    out = np.zeros(grid.shape, dtype=np.float32)
    x0, y0 = grid.origin_xy
    edge = 0.03
    for bx, by, hw, hl, ang, h in boxes:
        win = window(((by - y0) / grid.cell, (bx - x0) / grid.cell), (np.hypot(hw, hl) + 2 * edge) / grid.cell, grid.shape)
        if win is None:
            continue
        rs, cs, dr, dc = win
        dx, dy = dc * grid.cell, dr * grid.cell
        u = np.abs(dx * np.cos(ang) + dy * np.sin(ang)) - hw
        v = np.abs(-dx * np.sin(ang) + dy * np.cos(ang)) - hl
        sd = np.maximum(u, v).astype(np.float32)
        prof = h * (1.0 - smoothstep(-edge, edge, sd))
        np.maximum(out[rs, cs], prof, out=out[rs, cs])
    return out


def _stencils(albedo: F32, grid: GridSpec, rng: np.random.Generator, density: float) -> None:
    """Painted floor markings (bay codes, arrows): large, distinct, one of a kind each."""
    x0, y0, x1, y1 = grid.bounds_xy
    pts = _uniform_points(rng, (x0, y0, x1, y1), density)
    letters = "ABCDEFGHKLMNPRSTUVWXYZ"
    paint = [linear_from_srgb(c) for c in ([0.95, 0.95, 0.92], [0.85, 0.75, 0.1], [0.75, 0.15, 0.1], [0.1, 0.3, 0.7])]
    for x, y in pts:
        text = f"{letters[rng.integers(len(letters))]}{rng.integers(1, 99)}"
        height_m = rng.uniform(0.12, 0.3)
        scale = height_m / grid.cell / 22.0  # Hershey simplex capitals are ~22 px at scale 1
        thick = max(int(scale * 3), 1)
        col = paint[rng.integers(len(paint))]
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        pad = thick + 2
        mask = np.zeros((th + base + 2 * pad, tw + 2 * pad), np.uint8)
        cv2.putText(mask, text, (pad, pad + th), cv2.FONT_HERSHEY_SIMPLEX, scale, 255, thick, cv2.LINE_AA)
        # Rows grow with +y: flip so the text reads right in a top view (x right, y up).
        alpha = np.flipud(mask).astype(np.float32) / 255.0
        c0 = int((x - x0) / grid.cell)
        r0 = int((y - y0) / grid.cell)
        r1 = min(r0 + alpha.shape[0], albedo.shape[0])
        c1 = min(c0 + alpha.shape[1], albedo.shape[1])
        if r1 <= r0 or c1 <= c0:
            continue
        a = alpha[: r1 - r0, : c1 - c0, None]
        patch = albedo[r0:r1, c0:c1]
        patch[:] = patch * (1 - a) + col[None, None, :] * a


def _local(
    grid: GridSpec, cx: float, cy: float, radius: float
) -> tuple[slice, slice, F64, F64] | None:
    """The window of ``grid`` within ``radius`` metres of (cx, cy): slices and the world x
    (1, w) and y (h, 1) of its nodes; None outside."""
    win = window(((cy - grid.origin_xy[1]) / grid.cell, (cx - grid.origin_xy[0]) / grid.cell), radius / grid.cell, grid.shape)
    if win is None:
        return None
    rs, cs, dr, dc = win
    return rs, cs, cx + dc * grid.cell, cy + dr * grid.cell


def _blend(albedo: F32, rs: slice, cs: slice, alpha: F32, colour: F32) -> None:
    """albedo[rs, cs] = lerp(albedo, colour, alpha) in place; alpha (h, w), colour (3,) or (h, w, 3)."""
    patch = albedo[rs, cs]
    a = alpha[:, :, None]
    patch *= 1.0 - a
    patch += a * colour


def indoor(ctx: SiteContext) -> Layers:
    """A warehouse floor: repetitive tiles (with per-tile marbling), tape lines, rugs, and
    boxes with labels (sparse distinct objects); ceiling lamps light it unevenly."""
    rng, hg, tg = ctx.rng, ctx.height_grid, ctx.texel_grid
    bounds = hg.bounds_xy
    centres = _uniform_points(rng, bounds, density=0.25)
    boxes = [
        (float(cx), float(cy), rng.uniform(0.15, 0.35), rng.uniform(0.15, 0.35), rng.uniform(0, np.pi), rng.uniform(0.12, 0.4))
        for cx, cy in centres
    ]
    box_h = _box_field(hg, boxes)
    heights = box_h.astype(np.float64) + 0.002 * fbm(hg.shape, _cells(hg, 0.5), rng, octaves=2)

    shape = tg.shape
    x, y = tg.node_xy()
    ang = rng.uniform(-0.1, 0.1)
    grout, jitter = _tile_pattern(x, y, 0.45, 0.008, ang, rng)
    shade = 1.0 + 0.06 * jitter + 0.07 * fbm(shape, _cells(tg, 0.08), rng, octaves=5)
    shade += 0.04 * fbm(shape, _cells(tg, 1.5), rng, octaves=2)
    shade *= 1.0 - 0.6 * grout
    albedo = shade[:, :, None] * linear_from_srgb([0.7, 0.68, 0.64])[None, None, :]
    del shade, grout, jitter
    # Tape lines (yellow) across the floor.
    tape = linear_from_srgb([0.85, 0.7, 0.1])
    xf, yf = x.astype(np.float32), y.astype(np.float32)
    for _ in range(3):
        a = rng.uniform(0, np.pi)
        off = np.float32(rng.uniform(-2, 2))
        dist = np.abs(xf * np.float32(np.cos(a)) + yf * np.float32(np.sin(a)) - off)
        rows, cols = np.nonzero(dist < 0.031)
        if len(rows):
            rs, cs = slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1)
            _blend(albedo, rs, cs, 1.0 - smoothstep(0.025, 0.03, dist[rs, cs]), tape)
    # Rugs with stripes.
    sx0, sy0, sx1, sy1 = ctx.survey_xy
    for _ in range(max(1, int(rng.poisson(0.04 * (sx1 - sx0 + 2) * (sy1 - sy0 + 2))))):
        rx, ry = rng.uniform(sx0, sx1), rng.uniform(sy0, sy1)
        hw, hl, a = rng.uniform(0.4, 0.9), rng.uniform(0.3, 0.6), rng.uniform(0, np.pi)
        loc = _local(tg, rx, ry, np.hypot(hw, hl) + 0.02)
        if loc is None:
            continue
        rs, cs, lx, ly = loc
        u = (lx - rx) * np.cos(a) + (ly - ry) * np.sin(a)
        v = -(lx - rx) * np.sin(a) + (ly - ry) * np.cos(a)
        m = 1.0 - smoothstep(0.0, 0.01, (np.maximum(np.abs(u) - hw, np.abs(v) - hl)).astype(np.float32))
        col = linear_from_srgb(rng.uniform(0.15, 0.7, 3))
        stripes = (0.5 + 0.5 * np.sign(np.sin(2 * np.pi * u / rng.uniform(0.05, 0.15)))).astype(np.float32)
        weave = fbm(m.shape, _cells(tg, 0.03), rng, octaves=3)
        _blend(albedo, rs, cs, m, (0.7 + 0.3 * stripes + 0.1 * weave)[:, :, None] * col)
    _stencils(albedo, tg, rng, density=0.35)
    # Scuffs: low-contrast dark strokes.
    pts = _uniform_points(rng, tg.bounds_xy, density=6.0)
    radii = np.exp(rng.uniform(np.log(0.01), np.log(0.05), len(pts)))
    _splat_discs(albedo, tg, pts, radii, (albedo[0, 0][None, :] * 0.75).repeat(len(pts), 0).astype(np.float32), rng)
    # Boxes: cardboard tops with labels and barcodes.
    card = linear_from_srgb([0.62, 0.47, 0.3])
    for bx, by, hw, hl, a, _h in boxes:
        loc = _local(tg, bx, by, np.hypot(hw, hl) + 0.08)
        if loc is None:
            continue
        rs, cs, lx, ly = loc
        box_t = _resample(box_h, hg, GridSpec((float(lx[0, 0]), float(ly[0, 0])), tg.cell, (ly.shape[0], lx.shape[1])))
        on_box = smoothstep(0.01, 0.05, box_t)
        grain = 1.0 + 0.1 * fbm(on_box.shape, _cells(tg, 0.03), rng, octaves=4)
        _blend(albedo, rs, cs, on_box, grain[:, :, None] * card)
        lw, ll = hw * rng.uniform(0.3, 0.6), hl * rng.uniform(0.3, 0.6)
        ox, oy = rng.uniform(-0.3, 0.3) * hw, rng.uniform(-0.3, 0.3) * hl
        u = (lx - bx) * np.cos(a) + (ly - by) * np.sin(a) - ox
        v = -(lx - bx) * np.sin(a) + (ly - by) * np.cos(a) - oy
        lab = (np.maximum(np.abs(u) - lw, np.abs(v) - ll) < 0).astype(np.float32)
        bars = (np.sin(u * rng.uniform(150, 300) + 3 * np.sin(u * 37)) > 0.3) & (np.abs(v) < 0.5 * ll)
        ink = np.where(bars, 0.05, 0.9).astype(np.float32)
        _blend(albedo, rs, cs, lab, ink[:, :, None] * np.ones(3, np.float32))
    # Ceiling lamps on a grid: a static pattern of light pools.
    lamp_pitch = 2.5
    px = (xf / lamp_pitch) - np.floor(xf / lamp_pitch) - 0.5
    py = (yf / lamp_pitch) - np.floor(yf / lamp_pitch) - 0.5
    pools = (0.55 + 0.45 * np.exp(-(px * px + py * py) / 0.08)).astype(np.float32)
    np.clip(albedo, 0.0, 1.0, out=albedo)
    return Layers(
        heights=heights,
        albedo=albedo.astype(np.float32, copy=False),
        lighting=Lighting(90.0, 0.0, sun=0.45, ambient=0.55, shadows=False),
        light_pattern=pools,
        info={"boxes": len(boxes)},
    )


def tiles(ctx: SiteContext) -> Layers:
    """A flat tiled floor (a pool): one small square tile repeated everywhere, dark lane
    stripes laid in tiles, faint stains and a little debris; almost nothing unique."""
    rng, hg, tg = ctx.rng, ctx.height_grid, ctx.texel_grid
    heights = (0.0015 * ctx.relief * fbm(hg.shape, _cells(hg, 0.8), rng, octaves=2)).astype(np.float64)
    shape = tg.shape
    x, y = tg.node_xy()
    size = rng.uniform(0.04, 0.06)
    ang = rng.uniform(-0.05, 0.05)
    grout, jitter = _tile_pattern(x, y, size, 0.12 * size, ang, rng)
    ca, sa = np.cos(ang), np.sin(ang)
    col = np.floor((x * ca + y * sa) / size).astype(np.int64)
    # Lane stripes: bands of dark tiles across the floor, every ~2 m; a few odd (repaired) tiles.
    period = max(round(rng.uniform(1.8, 2.4) / size), 8)
    width = max(round(0.25 / size), 2)
    lane = ((col % period) < width)[:, :, None]
    accent = (np.abs(jitter) > 0.97)[:, :, None]
    tile = np.where(lane, linear_from_srgb([0.08, 0.1, 0.22]), linear_from_srgb([0.25, 0.42, 0.78]))
    tile = np.where(accent, linear_from_srgb([0.45, 0.6, 0.85]), tile)
    shade = 1.0 + 0.04 * jitter + 0.03 * fbm(shape, _cells(tg, 0.02), rng, octaves=3)
    albedo = np.asarray(tile * shade[:, :, None], dtype=np.float32)
    del tile, shade, lane, accent, col
    grout_col = linear_from_srgb([0.78, 0.8, 0.8])
    albedo = albedo * (1.0 - grout[:, :, None]) + grout[:, :, None] * grout_col
    del grout, jitter
    stains = smoothstep(0.6, 1.6, fbm(shape, _cells(tg, 0.6), rng, octaves=3))
    albedo *= (1.0 - 0.25 * stains)[:, :, None]
    pts = _uniform_points(rng, tg.bounds_xy, density=3.0)
    radii = np.exp(rng.uniform(np.log(0.005), np.log(0.02), len(pts)))
    palette = linear_from_srgb([[0.3, 0.25, 0.15], [0.6, 0.55, 0.4], [0.15, 0.2, 0.1]])
    cols = palette[rng.integers(0, len(palette), len(pts))]
    _splat_discs(albedo, tg, pts, radii, cols.astype(np.float32), rng)
    return Layers(
        heights=heights,
        albedo=np.clip(albedo, 0.0, 1.0).astype(np.float32),
        lighting=Lighting(80.0, rng.uniform(0, 360), sun=0.5, ambient=0.5, shadows=False),
        info={"tile_m": float(size), "lane_period_tiles": period, "debris": len(pts)},
    )


def _plank_pattern(x: F64, y: F64, width: float, length: float, rng: np.random.Generator) -> tuple[F32, F32, F64]:
    """Staggered planks along x: seam mask, a per-plank value in [-1, 1], the along-plank x."""
    row = np.floor(y / width)
    offset = rng.uniform(0, length, 4096)
    shift = offset[(row.astype(np.int64) * 2654435761) % 4096]
    u = (x + shift) / length
    fu = u - np.floor(u)
    fv = y / width - row
    edge_u = np.minimum(fu, 1 - fu) * length
    edge_v = np.minimum(fv, 1 - fv) * width
    seam = (1.0 - smoothstep(0.001, 0.003, np.minimum(edge_u, edge_v).astype(np.float32))).astype(np.float32)
    table = rng.uniform(-1, 1, 4096).astype(np.float32)
    key = (np.floor(u).astype(np.int64) * 73856093) ^ (row.astype(np.int64) * 19349663)
    return seam, table[key % 4096], x + shift


def hall(ctx: SiteContext) -> Layers:
    """An indoor sports hall: staggered wooden planks (repetitive along and across), long
    court lines, a centre circle, a few benches and mats, scuff marks, ceiling lamp pools."""
    rng, hg, tg = ctx.rng, ctx.height_grid, ctx.texel_grid
    bounds = hg.bounds_xy
    centres = _uniform_points(rng, bounds, density=0.04)
    boxes = []
    for cx, cy in centres:
        if rng.random() < 0.5:  # bench
            boxes.append((float(cx), float(cy), 0.15, rng.uniform(0.6, 1.0), rng.uniform(0, np.pi), rng.uniform(0.3, 0.45)))
        else:  # mat
            boxes.append((float(cx), float(cy), rng.uniform(0.4, 0.6), rng.uniform(0.8, 1.0), rng.uniform(0, np.pi), 0.05))
    box_h = _box_field(hg, boxes)
    heights = box_h.astype(np.float64) + 0.001 * fbm(hg.shape, _cells(hg, 0.5), rng, octaves=2)

    shape = tg.shape
    x, y = tg.node_xy()
    xb, yb = np.broadcast_to(x, shape), np.broadcast_to(y, shape)
    seam, tone, along = _plank_pattern(xb, yb, rng.uniform(0.07, 0.09), rng.uniform(0.6, 1.0), rng)
    warp = fbm(shape, _cells(tg, 0.15), rng, octaves=3)
    grain = np.sin(2 * np.pi * (yb / 0.012 + 0.8 * warp + 0.3 * np.sin(along / 0.4))).astype(np.float32)
    shade = 1.0 + 0.14 * tone + 0.07 * grain + 0.04 * fbm(shape, _cells(tg, 1.0), rng, octaves=2)
    shade *= 1.0 - 0.6 * seam
    albedo = shade[:, :, None] * linear_from_srgb([0.78, 0.58, 0.36])[None, None, :]
    del shade, grain, warp, seam, tone, along
    # Court lines: a few long straight lines on both axes and a centre circle.
    paints = [linear_from_srgb(c) for c in ([0.95, 0.95, 0.92], [0.1, 0.3, 0.75], [0.85, 0.2, 0.15])]
    xf, yf = xb.astype(np.float32), yb.astype(np.float32)
    sx0, sy0, sx1, sy1 = ctx.survey_xy
    for axis in (0, 1):
        lo, hi = (sx0, sx1) if axis == 0 else (sy0, sy1)
        coord = xf if axis == 0 else yf
        for _ in range(int(rng.integers(1, 3))):
            off = np.float32(rng.uniform(lo - 0.5, hi + 0.5))
            dist = np.abs(coord - off)
            _blend(albedo, slice(None), slice(None), 1.0 - smoothstep(0.022, 0.028, dist), paints[int(rng.integers(len(paints)))])
    ccx, ccy = rng.uniform(sx0, sx1), rng.uniform(sy0, sy1)
    ring = np.abs(np.hypot(xf - np.float32(ccx), yf - np.float32(ccy)) - np.float32(rng.uniform(1.2, 1.8)))
    _blend(albedo, slice(None), slice(None), 1.0 - smoothstep(0.022, 0.028, ring), paints[0])
    del ring
    # Scuffs (shoe marks): dark, sparse, small.
    pts = _uniform_points(rng, tg.bounds_xy, density=4.0)
    radii = np.exp(rng.uniform(np.log(0.006), np.log(0.03), len(pts)))
    _splat_discs(albedo, tg, pts, radii, np.tile(linear_from_srgb([0.25, 0.2, 0.16]), (len(pts), 1)), rng)
    # Benches (painted wood) and mats (blue foam).
    for bx, by, hw, hl, _a, h in boxes:
        loc = _local(tg, bx, by, np.hypot(hw, hl) + 0.05)
        if loc is None:
            continue
        rs, cs, lx, ly = loc
        box_t = _resample(box_h, hg, GridSpec((float(lx[0, 0]), float(ly[0, 0])), tg.cell, (ly.shape[0], lx.shape[1])))
        on_box = smoothstep(0.3 * h, 0.8 * h, box_t)
        col = linear_from_srgb([0.55, 0.35, 0.2] if h > 0.1 else [0.15, 0.3, 0.65])
        grain = 1.0 + 0.12 * fbm(on_box.shape, _cells(tg, 0.04), rng, octaves=4)
        _blend(albedo, rs, cs, on_box, grain[:, :, None] * col)
    lamp_pitch = 3.0
    px = (xf / lamp_pitch) - np.floor(xf / lamp_pitch) - 0.5
    py = (yf / lamp_pitch) - np.floor(yf / lamp_pitch) - 0.5
    pools = (0.6 + 0.4 * np.exp(-(px * px + py * py) / 0.06)).astype(np.float32)
    np.clip(albedo, 0.0, 1.0, out=albedo)
    return Layers(
        heights=heights,
        albedo=albedo.astype(np.float32, copy=False),
        lighting=Lighting(90.0, 0.0, sun=0.45, ambient=0.55, shadows=False),
        light_pattern=pools,
        info={"objects": len(boxes)},
    )


def _block_profile(grid: GridSpec, block: tuple[float, ...]) -> tuple[tuple[slice, slice], F32] | None:
    """One tilted block (x, y, half_w, half_l, angle, height, slope_u, slope_v) on ``grid``:
    its window and height profile (the top tilts by the slopes; 1.5 cm rounded edges)."""
    bx, by, hw, hl, ang, h, gu, gv = block
    edge = 0.015
    win = window(((by - grid.origin_xy[1]) / grid.cell, (bx - grid.origin_xy[0]) / grid.cell), (np.hypot(hw, hl) + 2 * edge) / grid.cell, grid.shape)
    if win is None:
        return None
    rs, cs, dr, dc = win
    dx, dy = dc * grid.cell, dr * grid.cell
    u = dx * np.cos(ang) + dy * np.sin(ang)
    v = -dx * np.sin(ang) + dy * np.cos(ang)
    sd = np.maximum(np.abs(u) - hw, np.abs(v) - hl).astype(np.float32)
    top = np.maximum(h + gu * u + gv * v, 0.2 * h)
    return (rs, cs), np.asarray(top * (1.0 - smoothstep(-edge, edge, sd)), dtype=np.float32)


def rubble(ctx: SiteContext) -> Layers:
    """A collapse site: mounds covered with tilted concrete, brick and plaster blocks of all
    sizes, gravel and dust between them; low sun with hard shadows."""
    rng, hg, tg = ctx.rng, ctx.height_grid, ctx.texel_grid
    bounds = hg.bounds_xy
    base = 0.04 * ctx.relief * fbm(hg.shape, _cells(hg, 2.0), rng, octaves=3)
    mounds = _blob_field(
        hg, [Blob(b.x, b.y, b.ra, b.rb, b.angle, b.height * ctx.relief, 2.0) for b in _rocks(rng, bounds, 0.12, (0.8, 1.6), (0.15, 0.3))], None
    )
    piles = smoothstep(-0.3, 0.6, fbm(hg.shape, _cells(hg, 1.5), rng, octaves=2))
    blocks: list[tuple[float, ...]] = []
    for cx, cy in _uniform_points(rng, bounds, density=14.0):
        row = int(np.clip((cy - hg.origin_xy[1]) / hg.cell, 0, hg.shape[0] - 1))
        col = int(np.clip((cx - hg.origin_xy[0]) / hg.cell, 0, hg.shape[1] - 1))
        if rng.random() > 0.25 + 0.75 * piles[row, col]:
            continue
        hw = float(np.exp(rng.uniform(np.log(0.04), np.log(0.3))))
        hl = hw * rng.uniform(0.4, 1.0)
        h = rng.uniform(0.3, 1.0) * min(hw, 0.25)
        blocks.append((float(cx), float(cy), hw, hl, rng.uniform(0, np.pi), h,
                       rng.uniform(-0.6, 0.6) * h / hw, rng.uniform(-0.6, 0.6) * h / hl))
    block_h = np.zeros(hg.shape, dtype=np.float32)
    for b in blocks:
        got = _block_profile(hg, b)
        if got is not None:
            (rs, cs), prof = got
            np.maximum(block_h[rs, cs], prof, out=block_h[rs, cs])
    gravel = _blob_field(hg, _rocks(rng, bounds, 15.0, (0.01, 0.05), (0.3, 0.7)), fbm(hg.shape, _cells(hg, 0.03), rng, octaves=2))
    ground = base + mounds
    heights = (ground + np.maximum(block_h, gravel)).astype(np.float64)

    shape = tg.shape
    dust = linear_from_srgb([0.62, 0.6, 0.56])
    albedo = dust[None, None, :] * (
        1.0 + 0.06 * fbm(shape, _cells(tg, 0.04), rng, octaves=4) + 0.08 * fbm(shape, _cells(tg, 0.8), rng, octaves=3)
    )[:, :, None]
    albedo *= _speckles(shape, _cells(tg, 0.006), rng, 0.3)[:, :, None]
    palette = linear_from_srgb([[0.7, 0.7, 0.68], [0.62, 0.3, 0.22], [0.88, 0.86, 0.8], [0.3, 0.3, 0.32], [0.5, 0.48, 0.44]])
    for b in blocks:
        got = _block_profile(tg, b)
        if got is None:
            continue
        (rs, cs), prof = got
        mask = smoothstep(0.002, 0.008, prof)
        col = palette[int(rng.integers(len(palette)))] * np.float32(rng.uniform(0.8, 1.1))
        wear = 1.0 + 0.2 * fbm(mask.shape, _cells(tg, 0.03), rng, octaves=3)
        _blend(albedo, rs, cs, mask, wear[:, :, None] * col)
    gravel_t = smoothstep(0.003, 0.01, _resample(gravel, hg, tg))
    albedo *= (1.0 - 0.35 * gravel_t)[:, :, None]
    del gravel_t
    np.clip(albedo, 0.0, 1.0, out=albedo)
    return Layers(
        heights=heights,
        albedo=albedo.astype(np.float32, copy=False),
        lighting=Lighting(rng.uniform(30, 40), rng.uniform(0, 360), sun=1.0, ambient=0.25, shadows=True),
        info={"blocks": len(blocks)},
    )


def plain(ctx: SiteContext) -> Layers:
    """Low texture: smooth sand with a gentle swell, faint low-contrast mottling and very few
    distinct things (a stone or a shell every few square metres)."""
    rng, hg, tg = ctx.rng, ctx.height_grid, ctx.texel_grid
    bounds = hg.bounds_xy
    base = 0.04 * ctx.relief * fbm(hg.shape, _cells(hg, 3.0), rng, octaves=3)
    blobs = _rocks(rng, bounds, density=0.3, radius=(0.03, 0.12), aspect=(0.3, 0.6))
    blobs += _boulders(rng, bounds, ctx.boulders)
    rocks = _blob_field(hg, blobs, fbm(hg.shape, _cells(hg, 0.05), rng, octaves=3))
    heights = (base + rocks).astype(np.float64)
    shape = tg.shape
    sand = linear_from_srgb([0.72, 0.7, 0.62])
    mottle = 1.0 + 0.04 * fbm(shape, _cells(tg, 0.5), rng, octaves=3) + 0.02 * fbm(shape, _cells(tg, 0.03), rng, octaves=3)
    albedo = mottle[:, :, None] * sand[None, None, :]
    del mottle
    rock_mask = smoothstep(0.004, 0.015, _resample(rocks, hg, tg))[:, :, None]
    albedo = albedo * (1 - rock_mask) + rock_mask * linear_from_srgb([0.5, 0.48, 0.42])
    pts = _uniform_points(rng, tg.bounds_xy, density=0.6)
    radii = np.exp(rng.uniform(np.log(0.008), np.log(0.025), len(pts)))
    cols = np.tile(linear_from_srgb([0.9, 0.88, 0.82]), (len(pts), 1))
    _splat_discs(albedo, tg, pts, radii, cols.astype(np.float32), rng)
    return Layers(
        heights=heights,
        albedo=np.clip(albedo, 0.0, 1.0).astype(np.float32),
        lighting=Lighting(75.0, rng.uniform(0, 360), sun=0.55, ambient=0.45, shadows=False),
        info={"rocks": len(blobs), "shells": len(pts)},
    )


def clear(ctx: SiteContext) -> Layers:
    """The underwater site in clear air (no degradation at all): a reference environment."""
    return underwater(ctx)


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


# --- assembly -------------------------------------------------------------------------------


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
    n_t = np.stack([_resample(normals[:, :, c], hg, tg) for c in range(3)], axis=2)
    n_t /= np.linalg.norm(n_t, axis=2, keepdims=True)
    shadow_t = _resample(shadow, hg, tg) if shadow is not None else None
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


__all__ = ["TERRAINS", "Layers", "Lighting", "SiteContext", "build_scene", "linear_from_srgb", "value_noise"]
