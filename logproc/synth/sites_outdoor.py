"""Outdoor site builders: underwater seafloor (and its clear-air twin), planetary regolith,
rubble and a plain low-texture ground, with their rocks, ripples and blocks."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from logproc.synth.noise import fbm, smoothstep, value_noise, window
from logproc.synth.scene import F32, GridSpec
from logproc.synth.site_layers import (
    Layers,
    Lighting,
    SiteContext,
    blend,
    cells,
    linear_from_srgb,
    local,
    resample,
    splat_discs,
    tile_pattern,
    uniform_points,
)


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


def _speckles(shape: tuple[int, int], cell: float, rng: np.random.Generator, contrast: float) -> F32:
    """A multiplier around 1 with sparse bright and dark specks (shell grit, dark grains)."""
    n = value_noise(shape, cell, rng)
    bright = smoothstep(1.8, 2.6, n)
    dark = smoothstep(1.8, 2.6, -n)
    return np.asarray(1.0 + contrast * (bright - dark), dtype=np.float32)


def _ripples(
    grid: GridSpec, rng: np.random.Generator, wavelength: float, amplitude: float, coverage: float
) -> F32:
    """Wind/current ripples: warped asymmetric sinusoid, present where a coarse mask is high."""
    x, y = grid.node_xy()
    ang = rng.uniform(0, np.pi)
    warp = fbm(grid.shape, cells(grid, 1.2), rng, octaves=3)
    phase = 2 * np.pi * (x * np.cos(ang) + y * np.sin(ang)) / wavelength + 1.6 * warp
    wave = (np.sin(phase) + 0.3 * np.sin(2 * phase + 0.7)).astype(np.float32)
    mask = smoothstep(-0.3 + (1 - coverage), 0.6 + (1 - coverage), fbm(grid.shape, cells(grid, 2.5), rng, octaves=2))
    return np.asarray(amplitude * wave * mask, dtype=np.float32)


def _rocks(
    rng: np.random.Generator,
    bounds: tuple[float, float, float, float],
    density: float,
    radius: tuple[float, float],
    aspect: tuple[float, float],
) -> list[Blob]:
    pts = uniform_points(rng, bounds, density)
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
    base = 0.08 * ctx.relief * fbm(hg.shape, cells(hg, 2.5), rng, octaves=4)
    ripples = _ripples(hg, rng, wavelength=rng.uniform(0.08, 0.12), amplitude=0.008, coverage=0.6)
    blobs = _rocks(rng, bounds, density=0.35, radius=(0.06, 0.32), aspect=(0.35, 0.7))
    blobs += _boulders(rng, bounds, ctx.boulders)
    lumps = fbm(hg.shape, cells(hg, 0.06), rng, octaves=3)
    rocks = _blob_field(hg, blobs, lumps)
    heights = (base + ripples + rocks).astype(np.float64)

    shape = tg.shape
    sand = linear_from_srgb([0.78, 0.74, 0.62])
    silt = linear_from_srgb([0.50, 0.52, 0.38])
    rock_col = linear_from_srgb([0.45, 0.42, 0.38])
    # Sand: low contrast at every scale, grit specks, darker debris in the ripple troughs.
    m_sand = 1.0 + 0.05 * fbm(shape, cells(tg, 0.05), rng, octaves=4)
    m_sand += 0.08 * fbm(shape, cells(tg, 0.4), rng, octaves=3)
    m_sand += 0.07 * fbm(shape, cells(tg, 0.012), rng, octaves=2)
    m_sand *= _speckles(shape, cells(tg, 0.006), rng, 0.25)
    m_sand *= 1.0 - 12.0 * np.clip(-resample(ripples, hg, tg), 0, None)
    # Silt / weed patches: darker, greener, more textured.
    patch = smoothstep(0.2, 0.9, fbm(shape, cells(tg, 1.5), rng, octaves=3))
    m_silt = (1.0 + 0.3 * fbm(shape, cells(tg, 0.03), rng, octaves=4)) * patch
    m_sand *= 1.0 - patch
    del patch
    albedo = m_sand[:, :, None] * sand + m_silt[:, :, None] * silt
    del m_sand, m_silt
    # Concrete slabs: a man-made, repetitive patch inside the surveyed area.
    sx0, sy0, sx1, sy1 = ctx.survey_xy
    cx, cy = rng.uniform(sx0, sx1), rng.uniform(sy0, sy1)
    half = 0.22 * min(sx1 - sx0, sy1 - sy0) + 0.3
    ang = rng.uniform(0, np.pi / 2)
    loc = local(tg, cx, cy, half * np.sqrt(2) + 0.05)
    if loc is not None:
        rs, cs, lx, ly = loc
        grout, jitter = tile_pattern(lx - cx, ly - cy, 0.3, 0.02, ang, rng)
        ca, sa = np.cos(ang), np.sin(ang)
        du = np.abs((lx - cx) * ca + (ly - cy) * sa)
        dv = np.abs(-(lx - cx) * sa + (ly - cy) * ca)
        inside = 1.0 - smoothstep(half - 0.02, half + 0.02, np.maximum(du, dv).astype(np.float32))
        wear = fbm(inside.shape, cells(tg, 0.05), rng, octaves=4)
        slab = (1.0 + 0.08 * jitter + 0.12 * wear) * (1.0 - 0.55 * grout)
        blend(albedo, rs, cs, inside, slab[:, :, None] * linear_from_srgb([0.62, 0.62, 0.58]))
    # Rocks: darker, mottled, with encrusting spots.
    for blob in blobs:
        loc = local(tg, blob.x, blob.y, 1.8 * max(blob.ra, blob.rb))
        if loc is None:
            continue
        rs, cs, lx, ly = loc
        sub = GridSpec((float(lx[0, 0]), float(ly[0, 0])), tg.cell, (ly.shape[0], lx.shape[1]))
        mask = smoothstep(0.004, 0.02, resample(rocks, hg, sub))
        mottle = (1.0 + 0.35 * fbm(sub.shape, cells(tg, 0.05), rng, octaves=4)) * (
            1.0 + 0.12 * fbm(sub.shape, cells(tg, 0.2), rng, octaves=2)
        )
        blend(albedo, rs, cs, mask, mottle[:, :, None] * rock_col)
    # Shells, pebbles and weed tufts: sparse, distinct, many scales.
    sb = ctx.texel_grid.bounds_xy
    pts = uniform_points(rng, sb, density=45.0)
    radii = np.exp(rng.uniform(np.log(0.006), np.log(0.03), len(pts)))
    palette = linear_from_srgb(
        [[0.95, 0.93, 0.88], [0.25, 0.22, 0.2], [0.85, 0.55, 0.35], [0.35, 0.45, 0.25], [0.6, 0.6, 0.65]]
    )
    cols = palette[rng.integers(0, len(palette), len(pts))] * rng.uniform(0.8, 1.1, (len(pts), 1)).astype(np.float32)
    splat_discs(albedo, tg, pts, radii, cols.astype(np.float32), rng)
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
    base = 0.05 * ctx.relief * fbm(hg.shape, cells(hg, 3.0), rng, octaves=3)
    dunes = _ripples(hg, rng, wavelength=rng.uniform(1.4, 2.2), amplitude=0.09 * ctx.relief, coverage=0.9)
    ripples = _ripples(hg, rng, wavelength=rng.uniform(0.1, 0.15), amplitude=0.006, coverage=0.5)
    # Craters: a bowl with a raised rim.
    craters = np.zeros(hg.shape, dtype=np.float32)
    crater_pts = uniform_points(rng, bounds, density=0.04)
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
    lumps = fbm(hg.shape, cells(hg, 0.05), rng, octaves=3)
    rocks = _blob_field(hg, blobs, lumps)
    heights = (base + dunes + ripples + craters + rocks).astype(np.float64)

    rocks_t = resample(rocks, hg, tg)
    craters_t = resample(craters, hg, tg)
    shape = tg.shape
    dust = linear_from_srgb([0.74, 0.52, 0.36])
    albedo = dust[None, None, :] * (
        1.0 + 0.04 * fbm(shape, cells(tg, 0.05), rng, octaves=4) + 0.08 * fbm(shape, cells(tg, 1.0), rng, octaves=3)
    )[:, :, None]
    albedo *= _speckles(shape, cells(tg, 0.008), rng, 0.3)[:, :, None]
    ejecta = np.clip(craters_t / 0.02, 0, 1)[:, :, None]
    albedo = albedo * (1.0 + 0.12 * ejecta)
    rock_mask = smoothstep(0.004, 0.015, rocks_t)[:, :, None]
    rock_alb = linear_from_srgb([0.42, 0.32, 0.26])[None, None, :] * (
        1.0 + 0.3 * fbm(shape, cells(tg, 0.04), rng, octaves=4)
    )[:, :, None]
    albedo = albedo * (1 - rock_mask) + rock_alb * rock_mask
    pts = uniform_points(rng, tg.bounds_xy, density=25.0)
    radii = np.exp(rng.uniform(np.log(0.005), np.log(0.02), len(pts)))
    palette = linear_from_srgb([[0.35, 0.26, 0.2], [0.55, 0.4, 0.3], [0.85, 0.7, 0.55]])
    cols = palette[rng.integers(0, len(palette), len(pts))]
    splat_discs(albedo, tg, pts, radii, cols.astype(np.float32), rng)
    return Layers(
        heights=heights,
        albedo=np.clip(albedo, 0.0, 1.0).astype(np.float32),
        lighting=Lighting(rng.uniform(20, 28), rng.uniform(0, 360), sun=1.0, ambient=0.18, shadows=True),
        info={"rocks": len(blobs), "craters": len(crater_pts), "pebbles": len(pts)},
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
    base = 0.04 * ctx.relief * fbm(hg.shape, cells(hg, 2.0), rng, octaves=3)
    mounds = _blob_field(
        hg, [Blob(b.x, b.y, b.ra, b.rb, b.angle, b.height * ctx.relief, 2.0) for b in _rocks(rng, bounds, 0.12, (0.8, 1.6), (0.15, 0.3))], None
    )
    piles = smoothstep(-0.3, 0.6, fbm(hg.shape, cells(hg, 1.5), rng, octaves=2))
    blocks: list[tuple[float, ...]] = []
    for cx, cy in uniform_points(rng, bounds, density=14.0):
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
    gravel = _blob_field(hg, _rocks(rng, bounds, 15.0, (0.01, 0.05), (0.3, 0.7)), fbm(hg.shape, cells(hg, 0.03), rng, octaves=2))
    ground = base + mounds
    heights = (ground + np.maximum(block_h, gravel)).astype(np.float64)

    shape = tg.shape
    dust = linear_from_srgb([0.62, 0.6, 0.56])
    albedo = dust[None, None, :] * (
        1.0 + 0.06 * fbm(shape, cells(tg, 0.04), rng, octaves=4) + 0.08 * fbm(shape, cells(tg, 0.8), rng, octaves=3)
    )[:, :, None]
    albedo *= _speckles(shape, cells(tg, 0.006), rng, 0.3)[:, :, None]
    palette = linear_from_srgb([[0.7, 0.7, 0.68], [0.62, 0.3, 0.22], [0.88, 0.86, 0.8], [0.3, 0.3, 0.32], [0.5, 0.48, 0.44]])
    for b in blocks:
        got = _block_profile(tg, b)
        if got is None:
            continue
        (rs, cs), prof = got
        mask = smoothstep(0.002, 0.008, prof)
        col = palette[int(rng.integers(len(palette)))] * np.float32(rng.uniform(0.8, 1.1))
        wear = 1.0 + 0.2 * fbm(mask.shape, cells(tg, 0.03), rng, octaves=3)
        blend(albedo, rs, cs, mask, wear[:, :, None] * col)
    gravel_t = smoothstep(0.003, 0.01, resample(gravel, hg, tg))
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
    base = 0.04 * ctx.relief * fbm(hg.shape, cells(hg, 3.0), rng, octaves=3)
    blobs = _rocks(rng, bounds, density=0.3, radius=(0.03, 0.12), aspect=(0.3, 0.6))
    blobs += _boulders(rng, bounds, ctx.boulders)
    rocks = _blob_field(hg, blobs, fbm(hg.shape, cells(hg, 0.05), rng, octaves=3))
    heights = (base + rocks).astype(np.float64)
    shape = tg.shape
    sand = linear_from_srgb([0.72, 0.7, 0.62])
    mottle = 1.0 + 0.04 * fbm(shape, cells(tg, 0.5), rng, octaves=3) + 0.02 * fbm(shape, cells(tg, 0.03), rng, octaves=3)
    albedo = mottle[:, :, None] * sand[None, None, :]
    del mottle
    rock_mask = smoothstep(0.004, 0.015, resample(rocks, hg, tg))[:, :, None]
    albedo = albedo * (1 - rock_mask) + rock_mask * linear_from_srgb([0.5, 0.48, 0.42])
    pts = uniform_points(rng, tg.bounds_xy, density=0.6)
    radii = np.exp(rng.uniform(np.log(0.008), np.log(0.025), len(pts)))
    cols = np.tile(linear_from_srgb([0.9, 0.88, 0.82]), (len(pts), 1))
    splat_discs(albedo, tg, pts, radii, cols.astype(np.float32), rng)
    return Layers(
        heights=heights,
        albedo=np.clip(albedo, 0.0, 1.0).astype(np.float32),
        lighting=Lighting(75.0, rng.uniform(0, 360), sun=0.55, ambient=0.45, shadows=False),
        info={"rocks": len(blobs), "shells": len(pts)},
    )


def clear(ctx: SiteContext) -> Layers:
    """The underwater site in clear air (no degradation at all): a reference environment."""
    return underwater(ctx)
