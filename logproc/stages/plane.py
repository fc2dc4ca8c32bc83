"""Localization over flat ground: match ortho-rectified views of the ground plane.

Surveys over a flat floor (seafloor, pool, hangar) defeat image-to-image matching when the
mission flies another altitude, pitch or heading than the map: the same patch of ground is
seen foreshortened, rotated, at another scale. When the map's points lie on one plane, this
stage removes the viewpoint instead of hoping the matcher copes: the query image and the map
images are both warped onto the plane (an ortho view, metres on the ground), matched there,
and each match lifts to a 2-D pixel of the query and a 3-D point on the plane for PnP.

* :func:`fit_ground_plane` — RANSAC plane of the map points; ``None`` when the map is not flat.
* :class:`PlaneLocalizer` — ``localize(image, camera, hypothesis)`` refines a pose guess
  (ortho views rendered with the guess, so the guess only needs to be roughly right);
  ``search(image, camera, up_cam)`` finds a guess with no prior but the gravity direction
  (IMU): the query is rectified to a nadir view, SIFT (rotation and scale invariant) matched
  against ortho tiles of the map, and the best 2-D similarity gives yaw, height and position.
* :func:`plane_localize` — the stage: seeds (anchors, search hits) tracked forward and
  backward through the mission (constant velocity, rotation from the gyro, levelled by
  gravity), search on what is left; a search hit must be confirmed before it seeds a track;
  then every pose is adjusted jointly with matches between consecutive mission frames and the
  gyro's rotations (:mod:`logproc.stages.plane_adjust`), which also adds failed frames that
  those matches tie to a localized neighbour.
* :func:`imu_at_frames` — gravity and gyro attitude at each frame, one pass over the IMU.

Conventions: ``up_cam`` (3,) is the unit "up" vector in the camera's optical frame (the
specific force an IMU measures at rest, normalised); the plane normal points to the map
cameras' side and is taken as "up". Ortho pixel (u, v) is the plane point
``origin + (u0 + r u) e1 + (v0 + r v) e2``.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from logproc.errors import LocalizationError
from logproc.files import write_atomic
from logproc.geometry import (
    Camera,
    FloatArray,
    Pose,
    exp_so3,
    rotation_error_deg,
    translation_error,
)
from logproc.recipes import PlaneConfig
from logproc.records import ImuSample, LocalizationStatus
from logproc.stages.features import Extractor, Features
from logproc.stages.matching import Matcher
from logproc.stages.plane_adjust import (
    MapLinks,
    RelativeRotation,
    adjust_on_plane,
    match_neighbours,
    pair_inliers,
)
from logproc.stages.pose_estimation import Correspondences, PoseEstimate, estimate_pose
from logproc.stages.query import FrameState, QueryFrame

Image = NDArray[np.uint8]


# --- the plane ----------------------------------------------------------------------------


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


# --- ortho views --------------------------------------------------------------------------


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


def _incidence_ok(plane: GroundPlane, centre: FloatArray, points_xyz: FloatArray, max_deg: float) -> NDArray[np.bool_]:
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
    pts = pts[_incidence_ok(plane, centre, pts, max_incidence_deg)]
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
    src = _undistorted(image, camera)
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
    inside &= _incidence_ok(plane, centre, world, max_incidence_deg)
    coarse = inside.reshape(us.shape).astype(np.uint8)
    mask = cv2.resize(coarse, (us.shape[1] * step, us.shape[0] * step), interpolation=cv2.INTER_NEAREST)
    mask = mask[: grid.height, : grid.width]
    mask = cv2.erode(mask, np.ones((2 * step + 1, 2 * step + 1), np.uint8)) > 0
    out[~mask] = 0
    return np.asarray(out, dtype=np.uint8), mask


def _undistorted(image: Image, camera: Camera) -> Image:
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


def _in_mask(features: Features, mask: NDArray[np.bool_]) -> Features:
    k = np.round(features.keypoints).astype(int)
    h, w = mask.shape
    ok = (k[:, 0] >= 0) & (k[:, 0] < w) & (k[:, 1] >= 0) & (k[:, 1] < h)
    ok[ok] = mask[k[ok, 1], k[ok, 0]]
    return features.subset(np.flatnonzero(ok))


def _apply_h(H: FloatArray, xy: FloatArray) -> FloatArray:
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


# --- the localizer ------------------------------------------------------------------------


@dataclass(frozen=True)
class PlaneFix:
    """A pose found by ortho matching and the links it rests on: the inliers' pixels
    ``points_xy`` (K, 2) in the undistorted camera and their ground points ``points_xyz`` (K, 3)."""

    estimate: PoseEstimate
    points_xy: FloatArray
    points_xyz: FloatArray

    @property
    def cam_from_world(self) -> Pose:
        return self.estimate.cam_from_world

    @property
    def world_from_cam(self) -> Pose:
        return self.estimate.world_from_cam

    @property
    def num_inliers(self) -> int:
        return self.estimate.num_inliers


class PlaneLocalizer:
    """Ortho matching against a flat map. ``map_images(i)`` gives map frame i's image (RGB,
    the same enhancement as the query's); ``map_poses`` (F,) cam_from_world of the map."""

    def __init__(
        self,
        plane: GroundPlane,
        map_poses: Sequence[Pose],
        map_cameras: Sequence[Camera],
        map_images: Callable[[int], Image],
        extractor: Extractor,
        matcher: Matcher,
        config: PlaneConfig,
        *,
        seed: int = 0,
    ) -> None:
        self.plane, self.config, self.seed = plane, config, seed
        self.map_poses, self.map_cameras = list(map_poses), [pinhole(c) for c in map_cameras]
        self.map_images, self.extractor, self.matcher = map_images, extractor, matcher
        focal = float(np.median([c.fx for c in self.map_cameras]))
        self.resolution = config.resolution * plane.camera_height / focal
        self.map_centres = np.stack([p.inverse().translation for p in self.map_poses])
        self._tiles: list[tuple[int, OrthoGrid, Any, NDArray[np.float32]]] | None = None

    # -- refine a guess

    def localize(self, image: Image, camera: Camera, guess: Pose, *, passes: int = 2) -> PlaneFix | None:
        """Refine ``guess`` (cam_from_world) by matching ortho views rendered with it, again
        from each new pose while it still moves; None when fewer than ``min_inliers`` agree."""
        cam = pinhole(camera)
        src = _undistorted(image, camera)
        estimate: PlaneFix | None = None
        for _ in range(passes):
            found = self._localize_once(src, cam, guess)
            if found is None:
                break
            moved = translation_error(found.estimate.world_from_cam, guess.inverse())
            estimate, guess = found, found.cam_from_world
            if moved < 0.02 * self.plane.camera_height:
                break
        return estimate

    def _localize_once(self, image: Image, camera: Camera, guess: Pose) -> PlaneFix | None:
        cfg = self.config
        grid = grid_around(
            ground_footprint(self.plane, guess, camera, cfg.max_incidence_deg), self.resolution, cfg.max_ortho_px
        )
        if grid is None:
            return None
        ortho, mask = render_ortho(image, self.plane, grid, guess, camera, cfg.max_incidence_deg)
        fq = _in_mask(self.extractor.extract(ortho), mask)
        if len(fq) < 8:
            return None
        chosen = self._map_frames_for(grid, mask)
        renders = []
        for j in chosen:
            m_ortho, m_mask = render_ortho(
                self.map_images(j), self.plane, grid, self.map_poses[j], self.map_cameras[j], cfg.max_incidence_deg
            )
            renders.append(_in_mask(self.extractor.extract(m_ortho), m_mask))
        H_q = image_from_ortho(self.plane, grid, guess, camera)
        pairs = [(m.indices[:, 0], m.indices[:, 1]) for m in self.matcher.match_many(fq, renders)]
        parts = []
        for fm, (iq, im) in zip(renders, pairs, strict=True):
            if len(iq) < 8:
                continue
            parts.append(
                Correspondences(
                    iq.astype(np.int64),
                    _apply_h(H_q, fq.keypoints[iq].astype(np.float64)),
                    self.plane.to_world(grid.plane_uv(fm.keypoints[im].astype(np.float64))),
                    np.arange(len(iq), dtype=np.int64),
                )
            )
        corr = Correspondences.concat(parts)
        est = estimate_pose(corr, camera, max_error_px=cfg.ransac_max_error_px, seed=self.seed)
        if est is None or est.num_inliers < cfg.min_inliers:
            return None
        return PlaneFix(est, corr.points_xy[est.inliers], corr.points_xyz[est.inliers])

    def _map_frames_for(self, grid: OrthoGrid, mask: NDArray[np.bool_]) -> list[int]:
        """The map frames that see most of the query's valid ortho pixels (nearer first on ties)."""
        ys, xs = np.nonzero(mask[::16, ::16])
        pts = self.plane.to_world(grid.plane_uv(np.c_[xs * 16, ys * 16].astype(np.float64)))
        scores = []
        for j, (pose, cam) in enumerate(zip(self.map_poses, self.map_cameras, strict=True)):
            uv, z = cam.project(pose, pts)
            ok = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
            ok &= _incidence_ok(self.plane, self.map_centres[j], pts, self.config.max_incidence_deg)
            rng = float(np.linalg.norm(pts[ok] - self.map_centres[j], axis=1).mean()) if ok.any() else np.inf
            scores.append((int(ok.sum()), -rng, j))
        scores.sort(reverse=True)
        return [j for n, _, j in scores[: self.config.map_frames] if n > 0]

    # -- no prior but gravity

    def search(self, image: Image, camera: Camera, up_cam: FloatArray) -> list[Pose]:
        """Pose guesses (best first) for a frame with no prior: nadir-rectified query vs the
        map's ortho tiles, SIFT + RANSAC similarity; yaw, height and position from it."""
        import cv2

        cfg, plane = self.config, self.plane
        cam = pinhole(camera)
        up = np.asarray(up_cam, dtype=np.float64) / np.linalg.norm(up_cam)
        R0 = align_up(np.eye(3), up, plane.normal_xyz)  # world_from_cam, heading arbitrary
        if (R0[:, 2] @ plane.normal_xyz) > -0.2:
            return []  # the camera does not look down at the ground
        h0 = plane.camera_height
        c0 = plane.origin_xyz + h0 * plane.normal_xyz
        guess0 = Pose(R0, c0).inverse()
        grid = grid_around(ground_footprint(plane, guess0, cam, cfg.max_incidence_deg), self.resolution, cfg.max_ortho_px)
        if grid is None:
            return []
        ortho, mask = render_ortho(_undistorted(image, camera), plane, grid, guess0, cam, cfg.max_incidence_deg)
        kq, dq = _sift(ortho, mask)
        if dq is None or len(kq) < 10:
            return []
        matcher = cv2.BFMatcher(cv2.NORM_L2)
        found: list[tuple[int, FloatArray]] = []
        for _, tgrid, dt, kt in self._search_tiles():
            if dt is None or len(kt) < 10:
                continue
            pairs = matcher.knnMatch(dq, dt, k=2)
            good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < 0.8 * p[1].distance]
            if len(good) < 10:
                continue
            a = kq[[g.queryIdx for g in good]]
            b = kt[[g.trainIdx for g in good]]
            S, inl = cv2.estimateAffinePartial2D(
                a, b, method=cv2.RANSAC, ransacReprojThreshold=4.0, maxIters=2000, confidence=0.999
            )
            if S is None:
                continue
            n_inl = int(inl.sum())
            if n_inl >= 10:
                # plane coordinates of the guess -> true plane coordinates (homogeneous 3x3)
                A = tgrid.to_plane @ np.vstack([S, [0.0, 0.0, 1.0]]) @ np.linalg.inv(grid.to_plane)
                found.append((n_inl, A))
        found.sort(key=lambda f: -f[0])
        guesses = []
        for _, A in found[: cfg.search_candidates]:
            scale = float(np.sqrt(abs(np.linalg.det(A[:2, :2]))))
            angle = float(np.arctan2(A[1, 0], A[0, 0]))
            rot = plane.frame @ _rot_z(angle) @ plane.frame.T
            foot = A @ np.r_[plane.to_plane(c0[None])[0], 1.0]
            centre = plane.to_world(foot[None, :2])[0] + scale * h0 * plane.normal_xyz
            guesses.append(Pose(rot @ R0, centre).inverse())
        return guesses

    def _search_tiles(self) -> list[tuple[int, OrthoGrid, Any, NDArray[np.float32]]]:
        """SIFT of every other map frame's ortho view (computed once)."""
        if self._tiles is None:
            self._tiles = []
            for j in range(0, len(self.map_poses), 2):
                cam, pose = self.map_cameras[j], self.map_poses[j]
                grid = grid_around(
                    ground_footprint(self.plane, pose, cam, self.config.max_incidence_deg),
                    self.resolution,
                    self.config.max_ortho_px,
                )
                if grid is None:
                    continue
                ortho, mask = render_ortho(
                    self.map_images(j), self.plane, grid, pose, cam, self.config.max_incidence_deg
                )
                k, d = _sift(ortho, mask)
                self._tiles.append((j, grid, d, k))
        return self._tiles


def _rot_z(angle: float) -> FloatArray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _sift(image: Image, mask: NDArray[np.bool_], max_features: int = 2000) -> tuple[NDArray[np.float32], Any]:
    import cv2

    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    gray = cv2.createCLAHE(clipLimit=3.0, tileGridSize=(8, 8)).apply(gray)  # murky views
    sift = cv2.SIFT_create(nfeatures=max_features)  # type: ignore[attr-defined]
    kps, desc = sift.detectAndCompute(gray, mask.astype(np.uint8) * 255)
    return np.array([k.pt for k in kps], dtype=np.float32).reshape(-1, 2), desc


# --- the stage ----------------------------------------------------------------------------


def _predict(frames: Sequence[QueryFrame], known: Sequence[tuple[int, Pose]], i: int) -> Pose:
    """Constant-velocity guess for frame i from the two nearest known (frame index,
    cam_from_world), nearest first; the rotation is the nearest one's (gravity corrects it)."""
    j, pose_j = known[0]
    if len(known) < 2 or frames[known[1][0]].stamp_ns == frames[j].stamp_ns:
        return pose_j
    k, pose_k = known[1]
    t_i, t_j, t_k = frames[i].stamp_ns, frames[j].stamp_ns, frames[k].stamp_ns
    alpha = (t_i - t_j) / (t_j - t_k)
    wj, wk = pose_j.inverse(), pose_k.inverse()
    return Pose(wj.rotation, wj.translation + alpha * (wj.translation - wk.translation)).inverse()


def _near_known(states: Sequence[FrameState], i: int, step: int, reach: int) -> list[tuple[int, Pose]]:
    """Up to two localized frames (index, cam_from_world) on one side of i (``step`` +1:
    before it, -1: after it), nearest first, within ``reach`` frames."""
    out: list[tuple[int, Pose]] = []
    for j in range(i - step, i - step * (reach + 1), -step):
        pose = states[j].cam_from_world if 0 <= j < len(states) and states[j].localized else None
        if pose is not None:
            out.append((j, pose))
            if len(out) == 2:
                break
    return out


class _Stage:
    """State of one run of :func:`plane_localize`."""

    def __init__(self, frames: Sequence[QueryFrame], states: list[FrameState], images: Callable[[int], Image],
                 imu: ImuAtFrames, localizer: PlaneLocalizer,
                 on_frame: Callable[[int, int], None] | None) -> None:
        self.frames, self.states, self.images, self.imu = frames, states, images, imu
        self.localizer, self.on_frame = localizer, on_frame
        self.cfg, self.plane = localizer.config, localizer.plane
        self.counts = {
            "tracked": 0, "searched": 0, "search_hits": 0, "search_pending": 0, "attempts": 0,
            "adjust_pairs": 0, "adjusted": 0, "adjust_added": 0,
        }
        self.attempted: set[tuple[int, int]] = set()  # (frame, the localized frame it was tried from)
        self.searched: set[int] = set()
        self.pending: dict[int, PlaneFix] = {}  # search hits not confirmed (yet)
        self.links: dict[int, MapLinks] = {}  # map links of the frames localized here

    def accept(self, i: int, est: PlaneFix, status: LocalizationStatus) -> None:
        self.states[i] = FrameState(
            status=status, stage="plane", cam_from_world=est.cam_from_world,
            num_inliers=est.num_inliers, num_matches=est.estimate.num_matches,
        )
        self.links[i] = MapLinks(est.points_xy, est.points_xyz)

    def predict(self, known: Sequence[tuple[int, Pose]], i: int) -> Pose:
        """Constant velocity for the centre; the rotation turned by the gyro since the nearest
        known frame, then levelled by gravity."""
        guess = _predict(self.frames, known, i)
        j = known[0][0]
        att_i, att_j = self.imu.attitude[i], self.imu.attitude[j]
        if att_i is not None and att_j is not None:
            wc = guess.inverse()
            guess = Pose(wc.rotation @ att_j.T @ att_i, wc.translation).inverse()
        return self.with_gravity(guess, i)

    def with_gravity(self, guess: Pose, i: int) -> Pose:
        up = self.imu.up[i] if i < len(self.imu.up) else None
        if up is None:
            return guess
        wc = guess.inverse()
        return Pose(align_up(wc.rotation, np.asarray(up), self.plane.normal_xyz), wc.translation).inverse()

    def jumped(self, est: PlaneFix, guess: Pose, max_move: float, max_deg: float) -> bool:
        world_from_guess = guess.inverse()
        return (
            translation_error(est.world_from_cam, world_from_guess) > max_move
            or rotation_error_deg(est.world_from_cam, world_from_guess) > max_deg
        )

    def try_frame(self, i: int, guess: Pose) -> PlaneFix | None:
        self.counts["attempts"] += 1
        est = self.localizer.localize(self.images(i), self.frames[i].camera, guess)
        if self.on_frame is not None:
            self.on_frame(i, int(est is not None))
        return est

    def track(self) -> int:
        """One forward and one backward sweep: each failed frame tried from its nearest
        localized frame on that side (coasting over up to ``max_gap`` failures)."""
        cfg, n, added = self.cfg, len(self.states), 0
        for step, order in ((1, range(n)), (-1, range(n - 1, -1, -1))):
            for i in order:
                if self.states[i].localized:
                    continue
                known = _near_known(self.states, i, step, cfg.max_gap + 4)
                if not known or abs(i - known[0][0]) > cfg.max_gap + 1:
                    continue
                key = (i, known[0][0])
                if key in self.attempted:
                    continue
                self.attempted.add(key)
                guess = self.predict(known, i)
                est = self.try_frame(i, guess)
                if est is not None and not self.jumped(
                    est, guess, cfg.max_jump_height * self.plane.camera_height, cfg.max_jump_deg
                ):
                    self.accept(i, est, LocalizationStatus.TEMPORAL)
                    added += 1
        return added

    def search(self) -> bool:
        """Search with no prior on failed frames far from localized ones until one hits."""
        cfg = self.cfg
        for i in _search_order(self.states, self.imu.up, cfg.search_stride, self.searched):
            if self.counts["searched"] >= cfg.search_frames:
                return False
            self.counts["searched"] += 1
            self.searched.add(i)
            up = self.imu.up[i]
            assert up is not None
            for guess in self.localizer.search(self.images(i), self.frames[i].camera, up):
                est = self.localizer.localize(self.images(i), self.frames[i].camera, self.with_gravity(guess, i), passes=3)
                if est is not None and self.confirmed(i, est):
                    self.counts["search_hits"] += 1
                    return True
        return False

    def confirmed(self, i: int, est: PlaneFix) -> bool:
        """Whether a search hit stands: on repeating ground a hit one period off can gather
        enough inliers, but it rarely has twice the threshold, a neighbour that tracks from
        it, or another hit nearby in time that agrees with it."""
        cfg = self.cfg
        self.accept(i, est, LocalizationStatus.ANCHOR)
        if est.num_inliers >= 2 * cfg.min_inliers:
            return True
        for k in (i + 1, i - 1):
            if not 0 <= k < len(self.states) or self.states[k].localized:
                continue
            guess = self.predict([(i, est.cam_from_world)], k)
            found = self.try_frame(k, guess)
            if found is not None and not self.jumped(
                found, guess, cfg.max_jump_height * self.plane.camera_height, cfg.max_jump_deg
            ):
                self.accept(k, found, LocalizationStatus.TEMPORAL)
                self.counts["tracked"] += 1
                return True
        step = self._typical_step()
        for j, other in list(self.pending.items()):
            gap = abs(i - j)
            if gap <= cfg.max_gap + 1 and not self.jumped(
                other, est.cam_from_world, 2 * step * gap + 0.05 * self.plane.camera_height, cfg.max_jump_deg
            ):
                self.accept(j, self.pending.pop(j), LocalizationStatus.ANCHOR)
                self.counts["search_hits"] += 1
                return True
        self.states[i] = FrameState(best_failed_inliers=est.num_inliers)
        self.links.pop(i, None)
        self.pending[i] = est
        self.counts["search_pending"] += 1
        return False

    def adjust(self, on_frame: Callable[[int], None] | None = None) -> None:
        """Adjust every localized pose jointly with the mission's own matches, and add the
        failed frames near them that those matches localize (see :mod:`plane_adjust`).
        ``on_frame(total)`` is called after each frame's features are matched."""
        cfg, states = self.cfg, self.states
        poses: dict[int, Pose] = {}
        links: dict[int, MapLinks] = {}
        for i, s in enumerate(states):
            if s.localized and s.cam_from_world is not None:
                poses[i] = s.cam_from_world
                links[i] = self.links.get(i) or MapLinks(self.frames[i].camera.undistort_points(s.link_xy), s.link_xyz)
        if not poses:
            return
        for i in range(len(states)):
            if i in poses:
                continue
            for step in (1, -1):
                known = _near_known(states, i, step, cfg.max_gap + 4)
                if known and abs(i - known[0][0]) <= cfg.max_gap + 1:
                    poses[i] = self.predict(known, i)
                    break
        cameras = {i: pinhole(self.frames[i].camera) for i in poses}
        pairs = match_neighbours(
            sorted(poses), lambda i: _undistorted(self.images(i), self.frames[i].camera), cameras,
            self.localizer.extractor, self.localizer.matcher, gap=cfg.adjust_gap,
            on_frame=None if on_frame is None else (lambda i: on_frame(len(poses))),
        )
        linked = {p.a for p in pairs} | {p.b for p in pairs} | {i for i in links if len(links[i].points_xy)}
        order = sorted(linked)
        attitude = self.imu.attitude
        relative = [
            RelativeRotation(a, b, att_b.T @ att_a)
            for a, b in itertools.pairwise(order)
            if b - a <= cfg.adjust_gap and a < len(attitude) and b < len(attitude)
            and (att_a := attitude[a]) is not None and (att_b := attitude[b]) is not None
        ] if cfg.gyro_sigma_deg > 0 else []
        fits = adjust_on_plane(
            self.plane.normal_xyz, self.plane.origin_xyz, {i: poses[i] for i in order}, cameras, links, pairs,
            relative=relative, rotation_px_per_rad=1.0 / np.radians(cfg.gyro_sigma_deg) if relative else 0.0,
            gap=cfg.adjust_gap, inlier_px=cfg.ransac_max_error_px,
        )
        self.counts["adjust_pairs"] = len(pairs)
        accepted: dict[int, Pose] = {}
        for i, fit in fits.items():
            if states[i].localized and fit.num_inliers >= cfg.min_inliers:
                accepted[i] = fit.cam_from_world
        # a failed frame joins when min_inliers of its matches with an accepted neighbour agree
        # with both poses; frames it joins through are themselves accepted, so a chain grows
        # only outward from frames the map localized
        support = pair_inliers(
            self.plane.normal_xyz, self.plane.origin_xyz, {i: f.cam_from_world for i, f in fits.items()},
            cameras, pairs, inlier_px=cfg.ransac_max_error_px,
        )
        added: dict[int, int] = {}
        while True:
            grown = False
            for p, count in zip(pairs, support, strict=True):
                for new, old in ((p.a, p.b), (p.b, p.a)):
                    if new not in fits or new in accepted or states[new].localized or old not in accepted:
                        continue
                    if count >= cfg.min_inliers:
                        accepted[new] = fits[new].cam_from_world
                        added[new] = count
                        grown = True
            if not grown:
                break
        for i, pose in accepted.items():
            if i in added:
                states[i] = FrameState(
                    status=LocalizationStatus.REFINED, stage="plane", cam_from_world=pose,
                    num_inliers=fits[i].num_inliers, num_matches=fits[i].num_links,
                )
            else:
                states[i].cam_from_world = pose
        self.counts["adjusted"] += len(accepted) - len(added)
        self.counts["adjust_added"] += len(added)

    def _typical_step(self) -> float:
        """Median distance between the centres of consecutive localized frames."""
        centres = [
            (i, s.cam_from_world.inverse().translation)
            for i, s in enumerate(self.states) if s.localized and s.cam_from_world is not None
        ]
        steps = [np.linalg.norm(b - a) for (i, a), (j, b) in itertools.pairwise(centres) if j == i + 1]
        return float(np.median(steps)) if steps else self.plane.camera_height


def plane_localize(
    frames: Sequence[QueryFrame],
    states: list[FrameState],
    images: Callable[[int], Image],
    imu: ImuAtFrames,
    localizer: PlaneLocalizer,
    *,
    on_frame: Callable[[int, int], None] | None = None,
    on_adjust_frame: Callable[[int], None] | None = None,
) -> dict[str, int]:
    """Localize the frames left failed (in place on ``states``): track outward from every
    localized frame, search with no prior where tracks do not reach; then adjust all poses
    with the mission's own matches and the gyro (``[plane] adjust``). Returns counts.
    ``on_frame(i, added)`` is called after each try, ``on_adjust_frame(total)`` after each of
    the adjustment's ``total`` frames is matched."""
    stage = _Stage(frames, states, images, imu, localizer, on_frame)
    cfg = localizer.config
    while True:
        while added := stage.track():
            stage.counts["tracked"] += added
        if all(s.localized for s in states) or cfg.gravity == "none" or not stage.search():
            break
    if cfg.adjust:
        stage.adjust(on_adjust_frame)
    return stage.counts


def _search_order(
    states: Sequence[FrameState], up_cam: Sequence[FloatArray | None], stride: int, skip: set[int]
) -> list[int]:
    """Failed frames with gravity (not in ``skip``), farthest from any localized frame first,
    at least ``stride`` apart."""
    n = len(states)
    localized = np.array([i for i, s in enumerate(states) if s.localized], dtype=np.int64)
    candidates = np.array(
        [i for i in range(n) if not states[i].localized and i not in skip and i < len(up_cam) and up_cam[i] is not None],
        dtype=np.int64,
    )
    if not len(candidates):
        return []
    if len(localized):
        pos = np.clip(np.searchsorted(localized, candidates), 1, len(localized)) - 1
        nxt = np.clip(pos + 1, 0, len(localized) - 1)
        distance = np.minimum(np.abs(candidates - localized[pos]), np.abs(candidates - localized[nxt]))
    else:
        distance = np.full(len(candidates), n)
    chosen: list[int] = []
    for i in candidates[np.lexsort((candidates, -distance))]:
        if all(abs(int(i) - j) >= stride for j in chosen):
            chosen.append(int(i))
    return chosen


# --- images kept for the stage ------------------------------------------------------------


def save_image(directory: Path, name: str, image: Image) -> None:
    """Keep ``image`` (H, W, 3) RGB as ``directory/name.jpg`` (quality 95; atomic)."""
    import cv2

    path = directory / f"{name}.jpg"
    if path.is_file():
        return
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
    if not ok:
        raise LocalizationError("cannot encode a frame for the plane stage", path=path)
    directory.mkdir(parents=True, exist_ok=True)
    write_atomic(path, data.tobytes())


def load_image(path: Path) -> Image:
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise LocalizationError(
            "cannot read a kept frame image", path=path, hint="run again with --overwrite to rebuild the caches"
        )
    return np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


@dataclass(frozen=True)
class ImuAtFrames:
    """What the IMU says at each frame stamp, in the IMU's axes (taken as the camera's):
    ``up`` (3,) the mean specific force within a window around the stamp, normalised (the "up"
    direction); ``attitude`` (3, 3) the gyro integrated from the first sample, start_from_body
    (relative rotations between frames: ``attitude[j].T @ attitude[i]``). None where no sample."""

    up: list[FloatArray | None]
    attitude: list[FloatArray | None]

    @staticmethod
    def none(num_frames: int) -> ImuAtFrames:
        return ImuAtFrames([None] * num_frames, [None] * num_frames)


def imu_at_frames(
    stamps_ns: Sequence[int], samples: Iterable[ImuSample], half_window_ns: int = 250_000_000
) -> ImuAtFrames:
    """Stream the IMU samples (time order) once: memory grows with the frames, not the rate."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    order = np.argsort(stamps, kind="stable")
    sorted_stamps = stamps[order]
    sums = np.zeros((len(stamps), 3))
    counts = np.zeros(len(stamps), dtype=np.int64)
    attitude: list[FloatArray | None] = [None] * len(stamps)
    rotation = np.eye(3)
    last: ImuSample | None = None
    next_frame = 0  # index into order: the next frame stamp the integration reaches
    for sample in samples:
        lo = int(np.searchsorted(sorted_stamps, sample.stamp_ns - half_window_ns))
        hi = int(np.searchsorted(sorted_stamps, sample.stamp_ns + half_window_ns, side="right"))
        if hi > lo:
            sums[order[lo:hi]] += np.asarray(sample.linear_acceleration_xyz, dtype=np.float64)
            counts[order[lo:hi]] += 1
        if last is not None:
            rate = np.asarray(last.angular_velocity_xyz, dtype=np.float64)
            while next_frame < len(order) and sorted_stamps[next_frame] <= sample.stamp_ns:
                dt = max(0, int(sorted_stamps[next_frame]) - last.stamp_ns) * 1e-9
                attitude[int(order[next_frame])] = rotation @ exp_so3(rate * dt)
                next_frame += 1
            rotation = rotation @ exp_so3(rate * (sample.stamp_ns - last.stamp_ns) * 1e-9)
        else:
            while next_frame < len(order) and sorted_stamps[next_frame] < sample.stamp_ns:
                next_frame += 1  # frames before the first sample get no attitude
        last = sample
    up: list[FloatArray | None] = []
    for total, n in zip(sums, counts, strict=True):
        norm = float(np.linalg.norm(total))
        up.append(total / norm if n and norm > 1e-9 else None)
    return ImuAtFrames(up, attitude)
