"""The simulated site: a height field (the exact geometry) with a texture pyramid on it.

World frame ``map``: x east, y north, z up (metres); the terrain is ``z = h(x, y)`` with ``h``
the bilinear interpolation of a node grid. That function *is* the ground truth geometry:
:meth:`Scene.height_at`, :meth:`Scene.surface_point` and the renderer all use it, so rendered
pixels, depth maps and triangulated points agree to floating-point precision.

Textures (albedo RGB, linear, and the baked static lighting) live on a finer node grid with a
mip pyramid; lookups pick the level from the pixel footprint (antialiasing).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from logproc.errors import SynthError
from logproc.synth import _kernels as _k

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class GridSpec:
    """A node grid over the xy plane: node (row j, col i) sits at ``origin + (i, j) * cell``."""

    origin_xy: tuple[float, float]
    cell: float
    shape: tuple[int, int]  # (rows along y, cols along x)

    @staticmethod
    def covering(bounds_xy: tuple[float, float, float, float], cell: float) -> GridSpec:
        """The grid of spacing ``cell`` covering ``(xmin, ymin, xmax, ymax)``."""
        xmin, ymin, xmax, ymax = bounds_xy
        cols = int(np.ceil((xmax - xmin) / cell)) + 1
        rows = int(np.ceil((ymax - ymin) / cell)) + 1
        return GridSpec((float(xmin), float(ymin)), float(cell), (rows, cols))

    @property
    def bounds_xy(self) -> tuple[float, float, float, float]:
        x0, y0 = self.origin_xy
        rows, cols = self.shape
        return x0, y0, x0 + (cols - 1) * self.cell, y0 + (rows - 1) * self.cell

    def node_xy(self) -> tuple[F64, F64]:
        """Node coordinates: x (1, cols) and y (rows, 1), for broadcasting."""
        x0, y0 = self.origin_xy
        rows, cols = self.shape
        x = x0 + np.arange(cols, dtype=np.float64)[None, :] * self.cell
        y = y0 + np.arange(rows, dtype=np.float64)[:, None] * self.cell
        return x, y

    def to_grid(self, xy: F64) -> tuple[F64, F64]:
        """World xy (N, 2) -> fractional (col, row) grid coordinates (N,), (N,)."""
        u = (xy[:, 0] - self.origin_xy[0]) / self.cell
        v = (xy[:, 1] - self.origin_xy[1]) / self.cell
        return u, v

    def as_dict(self) -> dict[str, Any]:
        return {"origin_xy": list(self.origin_xy), "cell_m": self.cell, "shape": list(self.shape)}


class HeightField:
    """``z = h(x, y)``: bilinear interpolation of heights (rows, cols) on a :class:`GridSpec`.

    Also keeps, per tile of ``tile`` cells, a bound on the slope ``|grad h|`` over the tile and
    its 8 neighbours: the ray caster's safe step (it never steps over the first hit).
    """

    def __init__(self, grid: GridSpec, heights: F64, *, tile: int = 4) -> None:
        heights = np.asarray(heights, dtype=np.float64)
        if heights.shape != grid.shape or min(grid.shape) < 2:
            raise SynthError(f"height grid shape {heights.shape} does not match {grid.shape}")
        if not np.all(np.isfinite(heights)):
            raise SynthError("height field has non-finite values")
        self.grid = grid
        self.heights = heights
        self._flat = heights.ravel()
        self.h_min = float(heights.min())
        self.h_max = float(heights.max())
        self.tile = int(tile)
        self.tile_len = self.tile * grid.cell
        self.slope_tiles = self._slope_bounds()

    def _slope_bounds(self) -> F64:
        """(tile_rows, tile_cols): max |grad h| over each tile dilated by one tile."""
        h = self.heights
        cell = self.grid.cell
        dx = np.abs(np.diff(h, axis=1)) / cell  # (rows, cols-1)
        dy = np.abs(np.diff(h, axis=0)) / cell  # (rows-1, cols)
        # Per cell (rows-1, cols-1): the bilinear gradient is a blend of the cell's edges.
        gx = np.maximum(dx[:-1, :], dx[1:, :])
        gy = np.maximum(dy[:, :-1], dy[:, 1:])
        g = np.sqrt(gx * gx + gy * gy)
        t = self.tile
        rows, cols = g.shape
        tr, tc = -(-rows // t), -(-cols // t)
        padded = np.zeros((tr * t, tc * t))
        padded[:rows, :cols] = g
        tiles = padded.reshape(tr, t, tc, t).max(axis=(1, 3))
        dilated = cv2.dilate(tiles.astype(np.float32), np.ones((3, 3), np.uint8))
        return np.asarray(dilated, dtype=np.float64)

    def height_at(self, xy: F64) -> F64:
        """Terrain height (N,) at world points xy (N, 2)."""
        xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        x0, y0 = self.grid.origin_xy
        return np.asarray(_k.heights_at(self.heights, x0, y0, self.grid.cell, xy))

    def height_and_gradient_at(self, xy: F64) -> tuple[F64, F64]:
        """Heights (N,) and gradients dh/dxy (N, 2) of the bilinear surface."""
        xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        x0, y0 = self.grid.origin_xy
        h, grad = _k.heights_grads_at(self.heights, x0, y0, self.grid.cell, xy)
        return np.asarray(h), np.asarray(grad)

    def trace(
        self, origins: F64, directions: F64, t_start: F64, *, tol_m: float = 5e-4, max_iter: int = 400
    ) -> F64:
        """Ray parameters (N,) of the first hits of ``o + t d`` (inf on a miss)."""
        x0, y0 = self.grid.origin_xy
        return np.asarray(
            _k.trace(
                origins, directions, t_start, self.heights, x0, y0, self.grid.cell,
                self.slope_tiles, self.tile, self.h_min, self.h_max, tol_m, max_iter,
            )
        )


class TexturePyramid:
    """Channels (rows, cols, C) float32 on a node grid, with Gaussian mip levels."""

    def __init__(self, grid: GridSpec, channels: F32, *, min_size: int = 8) -> None:
        data = np.ascontiguousarray(channels, dtype=np.float32)
        if data.ndim != 3 or data.shape[:2] != grid.shape:
            raise SynthError(f"texture shape {data.shape} does not match grid {grid.shape}")
        self.grid = grid
        self.levels: list[F32] = [data]
        while min(self.levels[-1].shape[:2]) >= 2 * min_size:
            nxt = cv2.pyrDown(self.levels[-1])
            if nxt.ndim == 2:
                nxt = nxt[:, :, None]
            self.levels.append(np.ascontiguousarray(nxt, dtype=np.float32))

        #: all levels in one buffer for the compiled lookups: level k at ``flat[offsets[k]:]``.
        self.flat = np.concatenate([lvl.ravel() for lvl in self.levels])
        sizes = [lvl.size for lvl in self.levels]
        self.offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        self.shapes = np.array([lvl.shape[:2] for lvl in self.levels], dtype=np.int64)

    @property
    def num_channels(self) -> int:
        return int(self.levels[0].shape[2])

    def sample(self, xy: F64, footprint_m: F64) -> F32:
        """Trilinear lookup (N, C) at world xy (N, 2) for pixels covering ``footprint_m`` (N,)."""
        xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        fp = np.ascontiguousarray(footprint_m, dtype=np.float64).reshape(-1)
        x0, y0 = self.grid.origin_xy
        return np.asarray(
            _k.trilinear(
                self.flat, self.offsets, self.shapes, self.num_channels,
                x0, y0, self.grid.cell, xy, fp,
            )
        )


@dataclass
class Scene:
    """The site: exact geometry (height field), texture (albedo RGB + baked light), normals.

    ``texture`` channels: 0-2 albedo (linear RGB, 0..1), 3 static lighting (sun/sky/ceiling,
    shadows included). ``normals`` are smooth unit normals (rows, cols, 3) on the height grid,
    used for light that moves with the vehicle (lamps).
    """

    env: str
    height: HeightField
    texture: TexturePyramid
    normals: F32
    sky_rgb: tuple[float, float, float] = (0.0, 0.0, 0.0)
    info: dict[str, Any] = field(default_factory=dict)

    # --- geometry -----------------------------------------------------------------------

    def height_at(self, xy: F64) -> F64:
        """Terrain height z (N,) at world xy (N, 2): the ground truth surface."""
        return self.height.height_at(xy)

    def normal_at(self, xy: F64) -> F32:
        """Smooth unit normals (N, 3) for shading (not the facets of the bilinear surface)."""
        xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        x0, y0 = self.height.grid.origin_xy
        n = np.asarray(_k.bilinear(self.normals, x0, y0, self.height.grid.cell, xy))
        return np.asarray(n / np.linalg.norm(n, axis=1, keepdims=True), dtype=np.float32)

    def surface_point(
        self, origins: F64, directions: F64, *, t_start: F64 | None = None
    ) -> tuple[F64, BoolArray]:
        """First intersection of rays ``o + t d`` with the terrain: t (N,) and hit (N,).

        ``origins`` (N, 3) or (3,), ``directions`` (N, 3) (need not be unit: t scales d).
        Rays that do not point down, or leave the height range, miss (t = inf). Safe steps
        from the tiles' slope bounds reach the first crossing without stepping over it;
        Newton steps then bring the residual to floating-point level. ``t_start`` (N,) may
        give a parameter known to lie before the first hit (a coarse pass) to save steps.
        """
        d = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 3)
        o = np.asarray(origins, dtype=np.float64)
        o = np.broadcast_to(o.reshape(-1, 3) if o.size != 3 else o.reshape(1, 3), d.shape)
        ts = np.zeros(len(d)) if t_start is None else np.ascontiguousarray(t_start, dtype=np.float64)
        t = self.height.trace(o, d, ts)
        return t, np.isfinite(t)

    def surface_points(self, origins: F64, directions: F64) -> tuple[F64, BoolArray]:
        """World points (N, 3) where the rays hit (NaN where they miss), and the hit mask."""
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        o = np.broadcast_to(np.asarray(origins, dtype=np.float64), d.shape)
        t, hit = self.surface_point(o, d)
        pts = np.full(d.shape, np.nan)
        pts[hit] = o[hit] + t[hit, None] * d[hit]
        return pts, hit

    def sample_texture(self, xy: F64, footprint_m: F64) -> F32:
        """Albedo RGB + static light (N, 4) at world xy (N, 2) for a pixel footprint (N,)."""
        return self.texture.sample(xy, footprint_m)

    def describe(self) -> dict[str, Any]:
        """What scene.json records about the site (no arrays)."""
        return {
            "env": self.env,
            "height_grid": self.height.grid.as_dict(),
            "texture_grid": self.texture.grid.as_dict(),
            "height_range_m": [self.height.h_min, self.height.h_max],
            **self.info,
        }
