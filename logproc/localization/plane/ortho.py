"""Ortho views: the ground plane seen from straight above, rendered from a posed image."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from logproc.frontend.features import Features
from logproc.geometry import (
    Camera,
    FloatArray,
    Pose,
    exp_so3,
)
from logproc.localization.plane.ground import GroundPlane

Image = NDArray[np.uint8]


@dataclass(frozen=True)
class OrthoGrid:
    """An axis-aligned window of the plane: ``origin_uv`` (2,) metres, ``resolution`` m/px."""

    origin_uv: FloatArray
    resolution: float
    width: int
    height: int

    @property
    def to_plane(self) -> FloatArray:
        """(3, 3) homogeneous: ortho pixel -> plane coordinates (metres)."""
        r = self.resolution
        return np.array([[r, 0.0, self.origin_uv[0]], [0.0, r, self.origin_uv[1]], [0.0, 0.0, 1.0]])

    def plane_uv(self, pixels: FloatArray) -> FloatArray:
        return np.asarray(self.origin_uv + self.resolution * np.asarray(pixels, np.float64), dtype=np.float64)


def image_from_ortho(plane: GroundPlane, grid: OrthoGrid, cam_from_world: Pose, camera: Camera) -> FloatArray:
    """Homography (3, 3): ortho pixel -> (undistorted) image pixel."""
    R, t = cam_from_world.rotation, cam_from_world.translation
    plane_to_cam = np.c_[R @ plane.axes_xyz[0], R @ plane.axes_xyz[1], R @ plane.origin_xyz + t]
    return np.asarray(camera.K @ plane_to_cam @ grid.to_plane, dtype=np.float64)


def incidence_ok(plane: GroundPlane, centre: FloatArray, points_xyz: FloatArray, max_deg: float) -> NDArray[np.bool_]:
    ray = points_xyz - centre
    cos = -(ray @ plane.normal_xyz) / np.maximum(np.linalg.norm(ray, axis=1), 1e-12)
    return np.asarray(cos > np.cos(np.radians(max_deg)))


def ground_footprint(
    plane: GroundPlane, cam_from_world: Pose, camera: Camera, max_incidence_deg: float, samples: int = 17
) -> FloatArray:
    """Plane coordinates (N, 2) of the image's pixels (a grid of samples) whose rays meet the
    plane at most ``max_incidence_deg`` from the normal; (0, 2) when none do."""
    world_from_cam = cam_from_world.inverse()
    gx, gy = np.meshgrid(np.linspace(0, camera.width - 1, samples), np.linspace(0, camera.height - 1, samples))
    pix = np.c_[gx.ravel(), gy.ravel(), np.ones(gx.size)]
    rays = (world_from_cam.rotation @ np.linalg.solve(camera.K, pix.T)).T
    centre = world_from_cam.translation
    denom = rays @ plane.normal_xyz
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -plane.height(centre[None])[0] / denom
    ok = (denom < -1e-9) & (s > 0)
    pts = centre + s[ok, None] * rays[ok]
    pts = pts[incidence_ok(plane, centre, pts, max_incidence_deg)]
    return plane.to_plane(pts) if len(pts) else np.zeros((0, 2))


def grid_around(plane_uv: FloatArray, resolution: float, max_px: int) -> OrthoGrid | None:
    if len(plane_uv) < 4:
        return None
    lo, hi = plane_uv.min(axis=0), plane_uv.max(axis=0)
    res = max(resolution, float((hi - lo).max()) / max_px)
    size = np.ceil((hi - lo) / res).astype(int)
    if size.min() < 32:
        return None
    return OrthoGrid(lo, res, int(size[0]), int(size[1]))


def render_ortho(
    image: Image, plane: GroundPlane, grid: OrthoGrid, cam_from_world: Pose, camera: Camera, max_incidence_deg: float
) -> tuple[Image, NDArray[np.bool_]]:
    """The image warped onto ``grid`` (H, W, 3) and its valid mask (H, W)."""
    import cv2

    H = image_from_ortho(plane, grid, cam_from_world, camera)
    src = undistorted(image, camera)
    out = cv2.warpPerspective(src, H, (grid.width, grid.height), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    # Validity on a coarse lattice, then upsampled: the exact per-pixel test is needless.
    step = 8
    us, vs = np.meshgrid(np.arange(0, grid.width + step, step), np.arange(0, grid.height + step, step))
    pix = np.c_[us.ravel(), vs.ravel(), np.ones(us.size)]
    proj = pix @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = proj[:, 0] / proj[:, 2], proj[:, 1] / proj[:, 2]
    inside = (proj[:, 2] > 0) & (x >= 0) & (x <= camera.width - 1) & (y >= 0) & (y <= camera.height - 1)
    centre = cam_from_world.inverse().translation
    world = plane.to_world(grid.plane_uv(pix[:, :2]))
    inside &= incidence_ok(plane, centre, world, max_incidence_deg)
    coarse = inside.reshape(us.shape).astype(np.uint8)
    mask = cv2.resize(coarse, (us.shape[1] * step, us.shape[0] * step), interpolation=cv2.INTER_NEAREST)
    mask = mask[: grid.height, : grid.width]
    mask = cv2.erode(mask, np.ones((2 * step + 1, 2 * step + 1), np.uint8)) > 0
    out[~mask] = 0
    return np.asarray(out, dtype=np.uint8), mask


def undistorted(image: Image, camera: Camera) -> Image:
    if not camera.has_distortion:
        return image
    import cv2

    dist = np.asarray(camera.distortion, dtype=np.float64)
    if camera.distortion_model == "equidistant":
        return np.asarray(cv2.fisheye.undistortImage(image, camera.K, dist[:4], Knew=camera.K))
    return np.asarray(cv2.undistort(image, camera.K, dist))


def pinhole(camera: Camera) -> Camera:
    """The camera without distortion (ortho views are rendered from undistorted images)."""
    return dataclasses.replace(camera, distortion_model="none", distortion=())


def features_in_mask(features: Features, mask: NDArray[np.bool_]) -> Features:
    k = np.round(features.keypoints).astype(int)
    h, w = mask.shape
    ok = (k[:, 0] >= 0) & (k[:, 0] < w) & (k[:, 1] >= 0) & (k[:, 1] < h)
    ok[ok] = mask[k[ok, 1], k[ok, 0]]
    return features.subset(np.flatnonzero(ok))


def apply_homography(H: FloatArray, xy: FloatArray) -> FloatArray:
    p = np.c_[xy, np.ones(len(xy))] @ H.T
    return np.asarray(p[:, :2] / p[:, 2:], dtype=np.float64)


def align_up(rotation_wc: FloatArray, up_cam: FloatArray, normal: FloatArray) -> FloatArray:
    """The smallest change of ``rotation_wc`` (world_from_cam, 3x3) that maps ``up_cam`` onto
    the plane normal: keeps the heading, takes roll and pitch from gravity."""
    current = rotation_wc @ up_cam
    axis = np.cross(current, normal)
    s, c = np.linalg.norm(axis), float(current @ normal)
    if s < 1e-12:
        return rotation_wc
    return np.asarray(exp_so3(axis / s * np.arctan2(s, c)) @ rotation_wc)
