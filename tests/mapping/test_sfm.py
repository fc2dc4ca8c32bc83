"""Incremental SfM recovers the camera path of a synthetic scene up to a similarity."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from logproc.errors import MapError
from logproc.frontend.features import Features
from logproc.frontend.matching import Matches
from logproc.geometry import Camera, Pose
from logproc.mapping.sfm import sequential_pairs, sfm_poses


class _SameIndex:
    """Keypoint k of one frame is keypoint k of every other (where both see the point)."""

    name = "same-index"

    def match(self, a: Features, b: Features) -> Matches:
        both = np.flatnonzero((a.scores > 0) & (b.scores > 0))  # score 0: point not in view
        return Matches(np.stack([both, both], axis=1), np.ones(len(both), np.float32))

    def match_many(self, a: Features, others: Sequence[Features]) -> list[Matches]:
        return [self.match(a, b) for b in others]


def _look_at(centre: np.ndarray, target: np.ndarray) -> Pose:
    z = (target - centre) / np.linalg.norm(target - centre)
    x = np.cross(np.array([0.0, 0.0, 1.0]), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return Pose.from_matrix(np.block([[np.stack([x, y, z], 1), centre[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]))


def _scene(num_frames: int, rng: np.random.Generator) -> tuple[Camera, list[Pose], list[Features]]:
    camera = Camera(width=640, height=480, fx=500.0, fy=500.0, cx=319.5, cy=239.5)
    points = rng.uniform([-2, -2, -0.5], [2, 2, 0.5], size=(600, 3))
    poses = [_look_at(np.array([-1.5 + 3.0 * k / (num_frames - 1), -4.0, 1.0]), np.zeros(3)) for k in range(num_frames)]
    features = []
    for pose in poses:
        cam = pose.inverse()
        xc = points @ cam.matrix[:3, :3].T + cam.matrix[:3, 3]
        uv = xc[:, :2] / xc[:, 2:] * 500.0 + np.array([319.5, 239.5]) + rng.normal(0, 0.3, (len(points), 2))
        inside = (xc[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < 640) & (uv[:, 1] >= 0) & (uv[:, 1] < 480)
        uv[~inside] = 0.0
        scores = inside.astype(np.float32)
        features.append(Features(uv.astype(np.float32), scores, np.zeros((len(points), 8), np.float32), (640, 480)))
    return camera, poses, features


def _umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    mu_s, mu_d = src.mean(0), dst.mean(0)
    cov = (dst - mu_d).T @ (src - mu_s) / len(src)
    u, d, vt = np.linalg.svd(cov)
    s = np.eye(3)
    s[2, 2] = np.sign(np.linalg.det(u @ vt))
    rot = u @ s @ vt
    scale = float(np.trace(np.diag(d) @ s) / ((src - mu_s) ** 2).sum(1).mean())
    return scale, rot, mu_d - scale * rot @ mu_s


def test_sfm_recovers_the_camera_path_up_to_similarity() -> None:
    rng = np.random.default_rng(0)
    camera, poses, features = _scene(8, rng)
    pairs = sequential_pairs(len(poses), 6, None, 0)
    result = sfm_poses([f"f{k}" for k in range(len(poses))], [camera] * len(poses), features, pairs, _SameIndex())
    assert result.num_registered == len(poses)
    assert result.num_points > 300
    est = np.array([p.translation for p in result.world_from_cam if p is not None])
    gt = np.array([p.translation for p in poses])
    scale, rot, shift = _umeyama(est, gt)
    aligned = est @ rot.T * scale + shift
    assert np.abs(aligned - gt).max() < 0.02 * np.linalg.norm(gt[-1] - gt[0])


def test_sequential_pairs_add_revisits_by_similarity() -> None:
    sim = np.eye(6)
    sim[0, 5] = sim[5, 0] = 0.9
    pairs = sequential_pairs(6, 2, sim, 1)
    assert {(i, i + 1) for i in range(5)} <= set(pairs)  # time neighbours
    assert (0, 5) in pairs  # the revisit
    assert len(pairs) <= 5 + 6 and all(i < j for i, j in pairs)


def test_sfm_without_overlap_is_an_error() -> None:
    rng = np.random.default_rng(1)
    camera, _, features = _scene(3, rng)
    blank = [Features(f.keypoints, np.zeros_like(f.scores), f.descriptors, f.image_size) for f in features]
    with pytest.raises(MapError, match="registered no images"):
        sfm_poses(["a", "b", "c"], [camera] * 3, blank, [(0, 1), (1, 2)], _SameIndex())
