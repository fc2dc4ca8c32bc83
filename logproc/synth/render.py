"""Ray-cast rendering of a :class:`~logproc.synth.scene.Scene` through a pinhole camera.

Pixel ``(u, v)`` (OpenCV convention: integer coordinates are pixel centres) looks along
``world_from_cam.rotation @ ((u - cx) / fx, (v - cy) / fy, 1)``; the ray parameter of the
hit is then exactly the pixel's depth ``z`` in the camera frame. The depth map and the
surface points of every frame are returned with the image, so tests and the map-building
checks know the geometry each pixel shows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from logproc.geometry import Camera, Pose
from logproc.synth import _kernels as _k
from logproc.synth.scene import F32, F64, BoolArray, Scene

#: distance (m) a fine ray starts before the nearest coarse depth around it.
_COARSE_MARGIN_M = 0.05


@dataclass(frozen=True)
class RenderOutput:
    """One rendered frame. Arrays are (H, W[, C]); misses have depth inf and NaN points."""

    albedo: F32  # (H, W, 3) linear RGB
    light: F32  # (H, W) static (baked) light
    normals: F32  # (H, W, 3) world unit normals at the hit points
    points: F64  # (H, W, 3) world points
    depth: F64  # (H, W) z in the camera frame (m)
    range_m: F32  # (H, W) distance camera centre -> point (m)
    hit: BoolArray  # (H, W)
    directions: F32  # (H, W, 3) world unit view directions (camera -> point)

    @property
    def radiance(self) -> F32:
        """Albedo x static light (H, W, 3): the clean image in linear light."""
        return np.asarray(self.albedo * self.light[:, :, None], dtype=np.float32)

    @property
    def height(self) -> int:
        return int(self.depth.shape[0])

    @property
    def width(self) -> int:
        return int(self.depth.shape[1])



def render(scene: Scene, camera: Camera, world_from_cam: Pose, *, coarse: int = 4) -> RenderOutput:
    """Render the scene seen by ``camera`` at ``world_from_cam`` (camera-to-world, optical frame).

    A coarse pass (every ``coarse``-th pixel) gives each fine ray a safe start a little before
    the nearest coarse depth around it; the fine pass then needs only a few steps.
    """
    h, w = camera.height, camera.width
    trace_grid: Any = _k.trace_grid  # numba dispatchers are untyped
    hf = scene.height
    x0, y0 = hf.grid.origin_xy
    origin = np.ascontiguousarray(world_from_cam.translation, dtype=np.float64)
    rot = np.ascontiguousarray(world_from_cam.rotation, dtype=np.float64)
    intr = (camera.fx, camera.fy, camera.cx, camera.cy)
    geo = (hf.heights, x0, y0, hf.grid.cell, hf.slope_tiles, hf.tile, hf.h_min, hf.h_max)
    march = (5e-4, 400)  # clearance tolerance (m) before polishing, max safe steps
    rows = np.arange(h, dtype=np.float64)
    cols = np.arange(w, dtype=np.float64)
    if coarse > 1:
        cr = np.unique(np.append(rows[::coarse], h - 1.0))
        cc = np.unique(np.append(cols[::coarse], w - 1.0))
        zeros = np.zeros((len(cr), len(cc)))
        tc = trace_grid(origin, rot, *intr, cr, cc, zeros, *geo, *march)
        tcoarse = np.where(np.isfinite(tc), tc, 0.0).astype(np.float32)
        # A miss anywhere nearby sends the fine ray back to the slab top (t_start 0).
        nearest = cv2.erode(tcoarse, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
        nearest = np.maximum(nearest.astype(np.float64) - _COARSE_MARGIN_M, 0.0)
        # Fine pixel r lies between coarse nodes ri and ri + 1; the eroded value at ri is the
        # minimum over nodes ri - 1 .. ri + 1, so it covers both.
        ri = np.searchsorted(cr, rows, side="right") - 1
        ci = np.searchsorted(cc, cols, side="right") - 1
        t_start = np.ascontiguousarray(nearest[ri][:, ci])
    else:
        t_start = np.zeros((h, w))
    depth = trace_grid(origin, rot, *intr, rows, cols, t_start, *geo, *march)
    tex = scene.texture
    tx0, ty0 = tex.grid.origin_xy
    albedo, light, normals, points, range_m, unit = _k.shade(
        origin, rot, *intr, depth,
        scene.normals, x0, y0, hf.grid.cell,
        tex.flat, tex.offsets, tex.shapes, tex.num_channels, tx0, ty0, tex.grid.cell,
        np.asarray(scene.sky_rgb, dtype=np.float32),
    )
    return RenderOutput(
        albedo=albedo, light=light, normals=normals, points=points, depth=depth,
        range_m=range_m, hit=np.isfinite(depth), directions=unit,
    )
