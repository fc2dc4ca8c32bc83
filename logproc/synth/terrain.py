"""Procedural sites per environment: height fields, albedo textures and baked static light.

Each builder makes the hard cases of its environment while keeping multi-scale detail that
learned features can match between passes: repetitive patterns (sand ripples, floor tiles),
low-texture areas (sand, regolith) and sparse distinct objects (rocks, pebbles, boxes,
labels). Objects are placed in world metres, so the geometry (height grid, ~1 cm) and the
albedo (texel grid, about one camera pixel) agree.
"""

from __future__ import annotations

from collections.abc import Callable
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
        if lumps is not None:
            d = d * (1.0 + 0.18 * lumps[rs, cs])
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


def underwater(ctx: SiteContext) -> Layers:
    """Seafloor: sand (low texture) with ripples (repetitive), silt/algae patches, shells and
    pebbles (multi-scale detail), scattered rocks and a patch of concrete slabs."""
    rng, hg, tg = ctx.rng, ctx.height_grid, ctx.texel_grid
    bounds = hg.bounds_xy
    base = 0.08 * fbm(hg.shape, _cells(hg, 2.5), rng, octaves=4)
    ripples = _ripples(hg, rng, wavelength=rng.uniform(0.08, 0.12), amplitude=0.008, coverage=0.6)
    blobs = _rocks(rng, bounds, density=0.35, radius=(0.06, 0.32), aspect=(0.35, 0.7))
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
    base = 0.05 * fbm(hg.shape, _cells(hg, 3.0), rng, octaves=3)
    dunes = _ripples(hg, rng, wavelength=rng.uniform(1.4, 2.2), amplitude=0.09, coverage=0.9)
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


def clear(ctx: SiteContext) -> Layers:
    """The underwater site in clear air (no degradation at all): a reference environment."""
    return underwater(ctx)


#: environment name -> terrain builder. Explicit mapping, no discovery.
TERRAINS: dict[str, TerrainBuilder] = {
    "underwater": underwater,
    "planetary": planetary,
    "indoor": indoor,
    "clear": clear,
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


def _photo_albedo(path: Path, grid: GridSpec) -> F32:
    """A user photo as albedo, scaled to cover the texel grid (aspect kept, centre crop)."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise SynthError(
            "cannot read the texture image", path=path, hint="give a PNG or JPEG photo (--texture)"
        )
    rows, cols = grid.shape
    ih, iw = img.shape[:2]
    scale = max(rows / ih, cols / iw)
    rw, rh = max(cols, round(iw * scale)), max(rows, round(ih * scale))
    img = cv2.resize(img, (rw, rh), interpolation=cv2.INTER_CUBIC if scale > 1 else cv2.INTER_AREA)
    r0, c0 = (rh - rows) // 2, (rw - cols) // 2
    rgb = img[r0 : r0 + rows, c0 : c0 + cols, ::-1].astype(np.float32) / 255.0
    return np.asarray(linear_from_srgb(rgb), dtype=np.float32)


def build_scene(
    env: str,
    bounds_xy: tuple[float, float, float, float],
    survey_xy: tuple[float, float, float, float],
    *,
    texel_m: float,
    seed: int,
    cell_m: float = 0.01,
    texture: Path | None = None,
) -> Scene:
    """The site of ``env`` over ``bounds_xy`` (xmin, ymin, xmax, ymax), seeded.

    ``texel_m`` is the albedo spacing (about the smallest pixel footprint), ``cell_m`` the
    height grid spacing. ``texture`` replaces the procedural albedo with a photo.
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
    layers = TERRAINS[env](SiteContext(hg, tg, survey_xy, rng))
    albedo = _photo_albedo(texture, tg) if texture is not None else layers.albedo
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
    info["texture"] = "photo" if texture is not None else "procedural"
    return Scene(
        env=env,
        height=HeightField(hg, layers.heights),
        texture=TexturePyramid(tg, channels),
        normals=normals,
        info=info,
    )


__all__ = ["TERRAINS", "Layers", "Lighting", "SiteContext", "build_scene", "linear_from_srgb", "value_noise"]
