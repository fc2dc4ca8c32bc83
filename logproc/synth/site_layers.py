"""What a site builder gets and returns (SiteContext, Layers, Lighting), and the shapes and
patterns the builders share (discs, tiles, blending, resampling between grids)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from logproc.synth.noise import smoothstep, window
from logproc.synth.scene import F32, F64, GridSpec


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


def resample(src: F64 | F32, src_grid: GridSpec, dst_grid: GridSpec) -> F32:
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


def cells(grid: GridSpec, metres: float) -> float:
    return metres / grid.cell


def uniform_points(
    rng: np.random.Generator, bounds: tuple[float, float, float, float], density: float
) -> F64:
    xmin, ymin, xmax, ymax = bounds
    count = int(rng.poisson(max(density * (xmax - xmin) * (ymax - ymin), 0.0)))
    return np.stack([rng.uniform(xmin, xmax, count), rng.uniform(ymin, ymax, count)], axis=1)


def splat_discs(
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


def tile_pattern(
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


def local(
    grid: GridSpec, cx: float, cy: float, radius: float
) -> tuple[slice, slice, F64, F64] | None:
    """The window of ``grid`` within ``radius`` metres of (cx, cy): slices and the world x
    (1, w) and y (h, 1) of its nodes; None outside."""
    win = window(((cy - grid.origin_xy[1]) / grid.cell, (cx - grid.origin_xy[0]) / grid.cell), radius / grid.cell, grid.shape)
    if win is None:
        return None
    rs, cs, dr, dc = win
    return rs, cs, cx + dc * grid.cell, cy + dr * grid.cell


def blend(albedo: F32, rs: slice, cs: slice, alpha: F32, colour: F32) -> None:
    """albedo[rs, cs] = lerp(albedo, colour, alpha) in place; alpha (h, w), colour (3,) or (h, w, 3)."""
    patch = albedo[rs, cs]
    a = alpha[:, :, None]
    patch *= 1.0 - a
    patch += a * colour
