"""The ground plane of a flat map: RANSAC fit and plane coordinates."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from logproc.geometry import (
    FloatArray,
)

Image = NDArray[np.uint8]


@dataclass(frozen=True)
class GroundPlane:
    """``origin_xyz`` (3,) a point of the plane, ``normal_xyz`` (3,) unit normal towards the
    cameras, ``axes_xyz`` (2, 3) orthonormal in-plane axes e1, e2 with e1 x e2 = normal."""

    origin_xyz: FloatArray
    normal_xyz: FloatArray
    axes_xyz: FloatArray
    inlier_fraction: float
    camera_height: float  # median height of the map cameras above the plane

    def to_world(self, plane_uv: FloatArray) -> FloatArray:
        """Plane coordinates (N, 2) in metres -> world points (N, 3)."""
        return np.asarray(self.origin_xyz + plane_uv @ self.axes_xyz, dtype=np.float64)

    def to_plane(self, points_xyz: FloatArray) -> FloatArray:
        """World points (N, 3) -> plane coordinates (N, 2) of their foot points."""
        return np.asarray((points_xyz - self.origin_xyz) @ self.axes_xyz.T, dtype=np.float64)

    def height(self, points_xyz: FloatArray) -> FloatArray:
        return np.asarray((points_xyz - self.origin_xyz) @ self.normal_xyz, dtype=np.float64)

    @property
    def frame(self) -> FloatArray:
        """(3, 3) columns e1, e2, normal: plane coordinates -> world directions."""
        return np.stack([self.axes_xyz[0], self.axes_xyz[1], self.normal_xyz], axis=1)


def fit_ground_plane(
    points_xyz: FloatArray,
    centres_xyz: FloatArray,
    *,
    tolerance: float,
    min_fraction: float,
    seed: int = 0,
    iterations: int = 400,
) -> GroundPlane | None:
    """RANSAC plane of ``points_xyz`` (P, 3) with the cameras ``centres_xyz`` (F, 3) on one
    side; the inlier band is ``tolerance`` x the cameras' median height. None when fewer than
    ``min_fraction`` of the points fit or the cameras straddle the plane."""
    pts = np.asarray(points_xyz, dtype=np.float64)
    if len(pts) < 20 or len(centres_xyz) == 0:
        return None
    rng = np.random.default_rng(seed)
    best: tuple[int, FloatArray, FloatArray] | None = None
    for _ in range(iterations):
        a, b, c = pts[rng.choice(len(pts), 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) < 1e-12:
            continue
        n = n / np.linalg.norm(n)
        h = (centres_xyz - a) @ n
        if np.median(h) < 0:
            n, h = -n, -h
        band = tolerance * float(np.median(h))
        if band <= 0:
            continue
        count = int((np.abs((pts - a) @ n) < band).sum())
        if best is None or count > best[0]:
            best = (count, a, n)
    if best is None:
        return None
    _, a, n = best
    for _ in range(3):  # least squares on the inliers, band from the refined heights
        band = tolerance * float(np.median((centres_xyz - a) @ n))
        inl = pts[np.abs((pts - a) @ n) < band]
        if len(inl) < 3:
            return None
        a = inl.mean(axis=0)
        n = np.linalg.svd(inl - a)[2][2]
        if np.median((centres_xyz - a) @ n) < 0:
            n = -n
    heights = (centres_xyz - a) @ n
    band = tolerance * float(np.median(heights))
    fraction = float((np.abs((pts - a) @ n) < band).mean())
    if fraction < min_fraction or float((heights > 0).mean()) < 0.95:
        return None
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    return GroundPlane(a, n, np.stack([e1, e2]), fraction, float(np.median(heights)))
