"""Procedural noise on grids: value noise, fBm, ridges, soft discs (all seeded, float32).

Every function takes a ``numpy.random.Generator`` and returns arrays of the grid's shape
``(rows, cols)``; nothing here knows metres — callers give sizes in grid cells.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

Grid = NDArray[np.float32]


def value_noise(shape: tuple[int, int], cell: float, rng: np.random.Generator) -> Grid:
    """Smooth noise (rows, cols) of unit variance-ish with features of ``cell`` grid cells.

    A random lattice upsampled with bicubic interpolation (cv2, so it is fast at any size),
    shifted by a random sub-cell offset so octaves do not share lattice lines.
    """
    rows, cols = shape
    cell = max(float(cell), 1.0)
    lat_r = int(np.ceil(rows / cell)) + 4
    lat_c = int(np.ceil(cols / cell)) + 4
    lattice = rng.standard_normal((lat_r, lat_c)).astype(np.float32)
    if cell <= 1.0:
        return lattice[:rows, :cols].copy()
    # Affine map output pixel -> lattice coordinate, with a random offset of 1-2 lattice cells.
    off_r, off_c = rng.uniform(1.0, 2.0, size=2)
    s = 1.0 / cell
    matrix = np.array([[s, 0.0, off_c], [0.0, s, off_r]], dtype=np.float64)
    out = cv2.warpAffine(
        lattice,
        matrix,
        (cols, rows),
        flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REFLECT,
    )
    return np.asarray(out, dtype=np.float32)


def fbm(
    shape: tuple[int, int],
    cell: float,
    rng: np.random.Generator,
    *,
    octaves: int = 5,
    gain: float = 0.5,
    min_cell: float = 1.5,
) -> Grid:
    """Fractal sum of :func:`value_noise` from ``cell`` down by halves, normalised to std 1.

    Octaves finer than ``min_cell`` cells are dropped (they would alias on the grid).
    """
    total = np.zeros(shape, dtype=np.float32)
    amp = 1.0
    size = float(cell)
    for _ in range(octaves):
        if size < min_cell:
            break
        total += np.float32(amp) * value_noise(shape, size, rng)
        amp *= gain
        size /= 2.0
    std = float(total.std())
    return total / np.float32(std if std > 1e-12 else 1.0)


def smoothstep(edge0: float, edge1: float, x: Grid) -> Grid:
    """Hermite step from 0 (x <= edge0) to 1 (x >= edge1), elementwise."""
    t = np.clip((x - np.float32(edge0)) / np.float32(edge1 - edge0), 0.0, 1.0)
    return np.asarray(t * t * (3.0 - 2.0 * t), dtype=np.float32)


def window(
    center_rc: tuple[float, float], radius: float, shape: tuple[int, int]
) -> tuple[slice, slice, NDArray[np.float64], NDArray[np.float64]] | None:
    """The grid window around a centre (row, col) covering ``radius`` cells, and the
    row/column offsets (dr (h, 1), dc (1, w)) of its cells from the centre; None when outside.
    """
    r, c = center_rc
    r0 = max(int(np.floor(r - radius)), 0)
    r1 = min(int(np.ceil(r + radius)) + 1, shape[0])
    c0 = max(int(np.floor(c - radius)), 0)
    c1 = min(int(np.ceil(c + radius)) + 1, shape[1])
    if r0 >= r1 or c0 >= c1:
        return None
    dr = (np.arange(r0, r1, dtype=np.float64) - r)[:, None]
    dc = (np.arange(c0, c1, dtype=np.float64) - c)[None, :]
    return slice(r0, r1), slice(c0, c1), dr, dc
