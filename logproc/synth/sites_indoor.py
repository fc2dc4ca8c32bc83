"""Indoor site builders: warehouse floor, tiled pool floor and sports hall, with their
boxes, painted markings and planks."""

from __future__ import annotations

import cv2
import numpy as np

from logproc.synth.noise import fbm, smoothstep, window
from logproc.synth.scene import F32, F64, GridSpec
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
    pts = uniform_points(rng, (x0, y0, x1, y1), density)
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


def indoor(ctx: SiteContext) -> Layers:
    """A warehouse floor: repetitive tiles (with per-tile marbling), tape lines, rugs, and
    boxes with labels (sparse distinct objects); ceiling lamps light it unevenly."""
    rng, hg, tg = ctx.rng, ctx.height_grid, ctx.texel_grid
    bounds = hg.bounds_xy
    centres = uniform_points(rng, bounds, density=0.25)
    boxes = [
        (float(cx), float(cy), rng.uniform(0.15, 0.35), rng.uniform(0.15, 0.35), rng.uniform(0, np.pi), rng.uniform(0.12, 0.4))
        for cx, cy in centres
    ]
    box_h = _box_field(hg, boxes)
    heights = box_h.astype(np.float64) + 0.002 * fbm(hg.shape, cells(hg, 0.5), rng, octaves=2)

    shape = tg.shape
    x, y = tg.node_xy()
    ang = rng.uniform(-0.1, 0.1)
    grout, jitter = tile_pattern(x, y, 0.45, 0.008, ang, rng)
    shade = 1.0 + 0.06 * jitter + 0.07 * fbm(shape, cells(tg, 0.08), rng, octaves=5)
    shade += 0.04 * fbm(shape, cells(tg, 1.5), rng, octaves=2)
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
            blend(albedo, rs, cs, 1.0 - smoothstep(0.025, 0.03, dist[rs, cs]), tape)
    # Rugs with stripes.
    sx0, sy0, sx1, sy1 = ctx.survey_xy
    for _ in range(max(1, int(rng.poisson(0.04 * (sx1 - sx0 + 2) * (sy1 - sy0 + 2))))):
        rx, ry = rng.uniform(sx0, sx1), rng.uniform(sy0, sy1)
        hw, hl, a = rng.uniform(0.4, 0.9), rng.uniform(0.3, 0.6), rng.uniform(0, np.pi)
        loc = local(tg, rx, ry, np.hypot(hw, hl) + 0.02)
        if loc is None:
            continue
        rs, cs, lx, ly = loc
        u = (lx - rx) * np.cos(a) + (ly - ry) * np.sin(a)
        v = -(lx - rx) * np.sin(a) + (ly - ry) * np.cos(a)
        m = 1.0 - smoothstep(0.0, 0.01, (np.maximum(np.abs(u) - hw, np.abs(v) - hl)).astype(np.float32))
        col = linear_from_srgb(rng.uniform(0.15, 0.7, 3))
        stripes = (0.5 + 0.5 * np.sign(np.sin(2 * np.pi * u / rng.uniform(0.05, 0.15)))).astype(np.float32)
        weave = fbm(m.shape, cells(tg, 0.03), rng, octaves=3)
        blend(albedo, rs, cs, m, (0.7 + 0.3 * stripes + 0.1 * weave)[:, :, None] * col)
    _stencils(albedo, tg, rng, density=0.35)
    # Scuffs: low-contrast dark strokes.
    pts = uniform_points(rng, tg.bounds_xy, density=6.0)
    radii = np.exp(rng.uniform(np.log(0.01), np.log(0.05), len(pts)))
    splat_discs(albedo, tg, pts, radii, (albedo[0, 0][None, :] * 0.75).repeat(len(pts), 0).astype(np.float32), rng)
    # Boxes: cardboard tops with labels and barcodes.
    card = linear_from_srgb([0.62, 0.47, 0.3])
    for bx, by, hw, hl, a, _h in boxes:
        loc = local(tg, bx, by, np.hypot(hw, hl) + 0.08)
        if loc is None:
            continue
        rs, cs, lx, ly = loc
        box_t = resample(box_h, hg, GridSpec((float(lx[0, 0]), float(ly[0, 0])), tg.cell, (ly.shape[0], lx.shape[1])))
        on_box = smoothstep(0.01, 0.05, box_t)
        grain = 1.0 + 0.1 * fbm(on_box.shape, cells(tg, 0.03), rng, octaves=4)
        blend(albedo, rs, cs, on_box, grain[:, :, None] * card)
        lw, ll = hw * rng.uniform(0.3, 0.6), hl * rng.uniform(0.3, 0.6)
        ox, oy = rng.uniform(-0.3, 0.3) * hw, rng.uniform(-0.3, 0.3) * hl
        u = (lx - bx) * np.cos(a) + (ly - by) * np.sin(a) - ox
        v = -(lx - bx) * np.sin(a) + (ly - by) * np.cos(a) - oy
        lab = (np.maximum(np.abs(u) - lw, np.abs(v) - ll) < 0).astype(np.float32)
        bars = (np.sin(u * rng.uniform(150, 300) + 3 * np.sin(u * 37)) > 0.3) & (np.abs(v) < 0.5 * ll)
        ink = np.where(bars, 0.05, 0.9).astype(np.float32)
        blend(albedo, rs, cs, lab, ink[:, :, None] * np.ones(3, np.float32))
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
    heights = (0.0015 * ctx.relief * fbm(hg.shape, cells(hg, 0.8), rng, octaves=2)).astype(np.float64)
    shape = tg.shape
    x, y = tg.node_xy()
    size = rng.uniform(0.04, 0.06)
    ang = rng.uniform(-0.05, 0.05)
    grout, jitter = tile_pattern(x, y, size, 0.12 * size, ang, rng)
    ca, sa = np.cos(ang), np.sin(ang)
    col = np.floor((x * ca + y * sa) / size).astype(np.int64)
    # Lane stripes: bands of dark tiles across the floor, every ~2 m; a few odd (repaired) tiles.
    period = max(round(rng.uniform(1.8, 2.4) / size), 8)
    width = max(round(0.25 / size), 2)
    lane = ((col % period) < width)[:, :, None]
    accent = (np.abs(jitter) > 0.97)[:, :, None]
    tile = np.where(lane, linear_from_srgb([0.08, 0.1, 0.22]), linear_from_srgb([0.25, 0.42, 0.78]))
    tile = np.where(accent, linear_from_srgb([0.45, 0.6, 0.85]), tile)
    shade = 1.0 + 0.04 * jitter + 0.03 * fbm(shape, cells(tg, 0.02), rng, octaves=3)
    albedo = np.asarray(tile * shade[:, :, None], dtype=np.float32)
    del tile, shade, lane, accent, col
    grout_col = linear_from_srgb([0.78, 0.8, 0.8])
    albedo = albedo * (1.0 - grout[:, :, None]) + grout[:, :, None] * grout_col
    del grout, jitter
    stains = smoothstep(0.6, 1.6, fbm(shape, cells(tg, 0.6), rng, octaves=3))
    albedo *= (1.0 - 0.25 * stains)[:, :, None]
    pts = uniform_points(rng, tg.bounds_xy, density=3.0)
    radii = np.exp(rng.uniform(np.log(0.005), np.log(0.02), len(pts)))
    palette = linear_from_srgb([[0.3, 0.25, 0.15], [0.6, 0.55, 0.4], [0.15, 0.2, 0.1]])
    cols = palette[rng.integers(0, len(palette), len(pts))]
    splat_discs(albedo, tg, pts, radii, cols.astype(np.float32), rng)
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
    centres = uniform_points(rng, bounds, density=0.04)
    boxes = []
    for cx, cy in centres:
        if rng.random() < 0.5:  # bench
            boxes.append((float(cx), float(cy), 0.15, rng.uniform(0.6, 1.0), rng.uniform(0, np.pi), rng.uniform(0.3, 0.45)))
        else:  # mat
            boxes.append((float(cx), float(cy), rng.uniform(0.4, 0.6), rng.uniform(0.8, 1.0), rng.uniform(0, np.pi), 0.05))
    box_h = _box_field(hg, boxes)
    heights = box_h.astype(np.float64) + 0.001 * fbm(hg.shape, cells(hg, 0.5), rng, octaves=2)

    shape = tg.shape
    x, y = tg.node_xy()
    xb, yb = np.broadcast_to(x, shape), np.broadcast_to(y, shape)
    seam, tone, along = _plank_pattern(xb, yb, rng.uniform(0.07, 0.09), rng.uniform(0.6, 1.0), rng)
    warp = fbm(shape, cells(tg, 0.15), rng, octaves=3)
    grain = np.sin(2 * np.pi * (yb / 0.012 + 0.8 * warp + 0.3 * np.sin(along / 0.4))).astype(np.float32)
    shade = 1.0 + 0.14 * tone + 0.07 * grain + 0.04 * fbm(shape, cells(tg, 1.0), rng, octaves=2)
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
            blend(albedo, slice(None), slice(None), 1.0 - smoothstep(0.022, 0.028, dist), paints[int(rng.integers(len(paints)))])
    ccx, ccy = rng.uniform(sx0, sx1), rng.uniform(sy0, sy1)
    ring = np.abs(np.hypot(xf - np.float32(ccx), yf - np.float32(ccy)) - np.float32(rng.uniform(1.2, 1.8)))
    blend(albedo, slice(None), slice(None), 1.0 - smoothstep(0.022, 0.028, ring), paints[0])
    del ring
    # Scuffs (shoe marks): dark, sparse, small.
    pts = uniform_points(rng, tg.bounds_xy, density=4.0)
    radii = np.exp(rng.uniform(np.log(0.006), np.log(0.03), len(pts)))
    splat_discs(albedo, tg, pts, radii, np.tile(linear_from_srgb([0.25, 0.2, 0.16]), (len(pts), 1)), rng)
    # Benches (painted wood) and mats (blue foam).
    for bx, by, hw, hl, _a, h in boxes:
        loc = local(tg, bx, by, np.hypot(hw, hl) + 0.05)
        if loc is None:
            continue
        rs, cs, lx, ly = loc
        box_t = resample(box_h, hg, GridSpec((float(lx[0, 0]), float(ly[0, 0])), tg.cell, (ly.shape[0], lx.shape[1])))
        on_box = smoothstep(0.3 * h, 0.8 * h, box_t)
        col = linear_from_srgb([0.55, 0.35, 0.2] if h > 0.1 else [0.15, 0.3, 0.65])
        grain = 1.0 + 0.12 * fbm(on_box.shape, cells(tg, 0.04), rng, octaves=4)
        blend(albedo, rs, cs, on_box, grain[:, :, None] * col)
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
