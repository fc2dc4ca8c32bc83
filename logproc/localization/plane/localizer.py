"""Ortho matching against a flat map: refine a pose guess, or search with gravity alone."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from logproc.frontend.features import Extractor
from logproc.frontend.matching import Matcher
from logproc.geometry import (
    Camera,
    FloatArray,
    Pose,
    translation_error,
)
from logproc.localization.config import PlaneConfig
from logproc.localization.plane.ground import GroundPlane
from logproc.localization.plane.ortho import (
    OrthoGrid,
    align_up,
    apply_homography,
    features_in_mask,
    grid_around,
    ground_footprint,
    image_from_ortho,
    incidence_ok,
    pinhole,
    render_ortho,
    undistorted,
)
from logproc.localization.pose_estimation import Correspondences, PoseEstimate, estimate_pose

Image = NDArray[np.uint8]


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
        from each new pose while it still moves (and has fewer than ``again_below_inliers``
        inliers, where set); None when fewer than ``min_inliers`` agree."""
        cam = pinhole(camera)
        src = undistorted(image, camera)
        again_below = self.config.again_below_inliers
        estimate: PlaneFix | None = None
        for _ in range(passes):
            found = self._localize_once(src, cam, guess)
            if found is None:
                break
            moved = translation_error(found.estimate.world_from_cam, guess.inverse())
            estimate, guess = found, found.cam_from_world
            if moved < 0.02 * self.plane.camera_height or 0 < again_below <= found.num_inliers:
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
        fq = features_in_mask(self.extractor.extract(ortho), mask)
        if len(fq) < 8:
            return None
        H_q = image_from_ortho(self.plane, grid, guess, camera)
        chosen = self._map_frames_for(grid, mask)
        batch = cfg.match_batch or max(1, len(chosen))
        parts: list[Correspondences] = []
        est = None
        for start in range(0, len(chosen), batch):
            renders = []
            for j in chosen[start : start + batch]:
                m_ortho, m_mask = render_ortho(
                    self.map_images(j), self.plane, grid, self.map_poses[j], self.map_cameras[j],
                    cfg.max_incidence_deg,
                )
                renders.append(features_in_mask(self.extractor.extract(m_ortho), m_mask))
            for fm, m in zip(renders, self.matcher.match_many(fq, renders), strict=True):
                iq, im = m.indices[:, 0], m.indices[:, 1]
                if len(iq) < 8:
                    continue
                parts.append(
                    Correspondences(
                        iq.astype(np.int64),
                        apply_homography(H_q, fq.keypoints[iq].astype(np.float64)),
                        self.plane.to_world(grid.plane_uv(fm.keypoints[im].astype(np.float64))),
                        np.arange(len(iq), dtype=np.int64),
                    )
                )
            corr = Correspondences.concat(parts)
            est = estimate_pose(corr, camera, max_error_px=cfg.ransac_max_error_px, seed=self.seed)
            if est is not None and est.num_inliers >= cfg.early_stop_inliers:
                break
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
            ok &= incidence_ok(self.plane, self.map_centres[j], pts, self.config.max_incidence_deg)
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
        ortho, mask = render_ortho(undistorted(image, camera), plane, grid, guess0, cam, cfg.max_incidence_deg)
        kq, dq = _sift(ortho, mask)
        if dq is None or len(kq) < 10:
            return []
        found: list[tuple[int, FloatArray]] = []
        for _, tgrid, dt, kt in self._search_tiles():
            if dt is None or len(kt) < 10:
                continue
            iq, it = _ratio_matches(dq, dt, 0.8)
            if len(iq) < 10:
                continue
            a, b = kq[iq], kt[it]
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


def _ratio_matches(
    a: NDArray[np.float32], b: NDArray[np.float32], ratio: float
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Nearest neighbours of ``a`` (N, D) in ``b`` (M >= 2, D) that pass Lowe's ratio test on
    L2 distances: indices (K,) into ``a`` and into ``b``. What OpenCV's brute-force
    ``knnMatch(k=2)`` gives, as one matrix product."""
    import torch

    ta = torch.from_numpy(np.ascontiguousarray(a, np.float32))
    tb = torch.from_numpy(np.ascontiguousarray(b, np.float32))
    d2 = (ta.square().sum(1, keepdim=True) - 2 * ta @ tb.T + tb.square().sum(1)[None]).clamp_min_(0)
    best = torch.topk(d2, 2, dim=1, largest=False)
    rows = torch.nonzero(best.values[:, 0] < ratio**2 * best.values[:, 1])[:, 0]
    return rows.numpy().astype(np.int64), best.indices[rows, 0].numpy().astype(np.int64)


def _sift(image: Image, mask: NDArray[np.bool_], max_features: int = 2000) -> tuple[NDArray[np.float32], Any]:
    import cv2

    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    gray = cv2.createCLAHE(clipLimit=3.0, tileGridSize=(8, 8)).apply(gray)  # murky views
    sift = cv2.SIFT_create(nfeatures=max_features)  # type: ignore[attr-defined]
    kps, desc = sift.detectAndCompute(gray, mask.astype(np.uint8) * 255)
    return np.array([k.pt for k in kps], dtype=np.float32).reshape(-1, 2), desc
