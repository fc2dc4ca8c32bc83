from __future__ import annotations

import numpy as np
import pytest

from logproc.errors import GeometryError
from logproc.geometry import (
    Camera,
    Pose,
    exp_so3,
    log_so3,
    matrix_from_quat_xyzw,
    ns_from_sec,
    quat_xyzw_from_matrix,
    rotation_error_deg,
    sec_text_from_ns,
)


def random_pose(rng: np.random.Generator) -> Pose:
    q = rng.normal(size=4)
    return Pose.from_quat_xyzw(q, rng.normal(size=3))


def test_quaternion_roundtrip_and_order() -> None:
    # 90 degrees about z: xyzw = (0, 0, sin45, cos45)
    s = np.sqrt(0.5)
    rot = matrix_from_quat_xyzw([0, 0, s, s])
    np.testing.assert_allclose(rot @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    pose = Pose.from_quat_wxyz([s, 0, 0, s], [0, 0, 0])
    np.testing.assert_allclose(pose.rotation, rot, atol=1e-12)
    np.testing.assert_allclose(pose.quat_wxyz, [s, 0, 0, s], atol=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        back = quat_xyzw_from_matrix(matrix_from_quat_xyzw(q))
        assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-9


def test_zero_quaternion_rejected() -> None:
    with pytest.raises(GeometryError):
        Pose.from_quat_xyzw([0, 0, 0, 0], [0, 0, 0])


def test_compose_inverse_and_pycolmap() -> None:
    rng = np.random.default_rng(1)
    a, b = random_pose(rng), random_pose(rng)
    np.testing.assert_allclose((a @ a.inverse()).matrix, np.eye(4), atol=1e-12)
    np.testing.assert_allclose((a @ b).matrix, a.matrix @ b.matrix, atol=1e-12)
    pts = rng.normal(size=(5, 3))
    np.testing.assert_allclose(a.transform(pts), (a.matrix @ np.c_[pts, np.ones(5)].T).T[:, :3])
    back = Pose.from_pycolmap(a.to_pycolmap())
    np.testing.assert_allclose(back.matrix, a.matrix, atol=1e-12)


def test_rotation_error_sign_invariant() -> None:
    q = np.array([0.1, -0.3, 0.5, 0.8])
    a = Pose.from_quat_xyzw(q, [0, 0, 0])
    b = Pose.from_quat_xyzw(-q, [0, 0, 0])
    assert rotation_error_deg(a, b) < 1e-6
    c = Pose(exp_so3(np.array([0.0, 0.0, np.radians(10)])) @ a.rotation, [0, 0, 0])
    assert rotation_error_deg(a, c) == pytest.approx(10.0, abs=1e-9)


def test_log_exp_and_interpolation() -> None:
    v = np.array([0.3, -0.2, 0.9])
    np.testing.assert_allclose(log_so3(exp_so3(v)), v, atol=1e-12)
    a = Pose.identity()
    b = Pose(exp_so3(np.array([0, 0, 1.0])), [2.0, 0, 0])
    mid = a.interpolate(b, 0.5)
    np.testing.assert_allclose(log_so3(mid.rotation), [0, 0, 0.5], atol=1e-12)
    np.testing.assert_allclose(mid.translation, [1, 0, 0])


def test_time_helpers_exact() -> None:
    assert ns_from_sec("1700000000.1") == 1_700_000_000_100_000_000
    assert ns_from_sec("1700086400.000000001") == 1_700_086_400_000_000_001
    assert sec_text_from_ns(1_700_000_000_100_000_000) == "1700000000.100000000"
    assert ns_from_sec(sec_text_from_ns(123_456_789_012)) == 123_456_789_012


def test_camera_projection_and_scaling() -> None:
    cam = Camera(640, 480, 500.0, 500.0, 319.5, 239.5)
    uv, z = cam.project(Pose.identity(), np.array([[0.0, 0.0, 2.0], [1.0, 0.0, 2.0]]))
    np.testing.assert_allclose(uv, [[319.5, 239.5], [569.5, 239.5]])
    np.testing.assert_allclose(z, [2, 2])
    half = cam.scaled(0.5)
    assert (half.width, half.height, half.cx) == (320, 240, 159.5)
    assert cam.to_pycolmap().model.name == "PINHOLE"
    with pytest.raises(GeometryError):
        Camera(0, 480, 1, 1, 0, 0)


def test_pycolmap_camera_uses_colmap_pixel_convention() -> None:
    from logproc.geometry import colmap_from_opencv_pixels, opencv_from_colmap_pixels

    cam = Camera(640, 480, 500.0, 400.0, 319.5, 239.5)
    colmap_cam = cam.to_pycolmap()
    point_cam = np.array([0.2, -0.1, 2.0])
    uv_opencv, _ = cam.project(Pose.identity(), point_cam[None])
    uv_colmap = np.asarray(colmap_cam.img_from_cam(point_cam[None]))
    np.testing.assert_allclose(uv_colmap, colmap_from_opencv_pixels(uv_opencv), atol=1e-9)
    np.testing.assert_allclose(opencv_from_colmap_pixels(uv_colmap), uv_opencv, atol=1e-9)
