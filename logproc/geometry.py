"""Poses, quaternions and camera models: every convention of logproc lives here.

Conventions
-----------
- A :class:`Pose` is a rigid transform named after its direction: ``world_from_cam`` maps
  points in the camera frame to the world (map) frame, ``cam_from_world`` the reverse (what
  COLMAP / pycolmap store). ``a_from_c = a_from_b @ b_from_c``.
- Quaternions are unit, and their component order is in every name: ``quat_xyzw`` (ROS,
  Foxglove, scipy, pycolmap/Eigen) or ``quat_wxyz`` (TUM files store xyzw too; evo's arrays are
  wxyz). No call site reorders components by hand: use the constructors and accessors here.
- Camera axes: OpenCV optical frame (x right, y down, z forward).
- Time: integer nanoseconds (see :func:`ns_from_sec`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from logproc.errors import GeometryError

FloatArray = NDArray[np.float64]

NS_PER_S = 1_000_000_000


def ns_from_sec(seconds: float | str) -> int:
    """Seconds (float or decimal string, as in TUM files) to integer nanoseconds, rounded.

    A decimal string is parsed exactly, so ``"1700000000.1"`` gives ``1700000000100000000``.
    """
    if isinstance(seconds, str):
        text = seconds.strip()
        sign = -1 if text.startswith("-") else 1
        text = text.lstrip("+-")
        whole, _, frac = text.partition(".")
        frac = (frac + "0000000000")[:10]
        ns = int(whole or "0") * NS_PER_S + int(frac[:9])
        if int(frac[9]) >= 5:
            ns += 1
        return sign * ns
    return round(seconds * NS_PER_S)



def sec_text_from_ns(ns: int) -> str:
    """Exact decimal seconds for text files (TUM): ``1700000000100000000 -> '1700000000.100000000'``."""
    sign = "-" if ns < 0 else ""
    ns = abs(ns)
    return f"{sign}{ns // NS_PER_S}.{ns % NS_PER_S:09d}"


def split_stamp(ns: int) -> tuple[int, int]:
    """Nanoseconds to the ROS ``(sec, nanosec)`` pair."""
    return ns // NS_PER_S, ns % NS_PER_S


def join_stamp(sec: int, nanosec: int) -> int:
    """ROS ``(sec, nanosec)`` to nanoseconds."""
    return int(sec) * NS_PER_S + int(nanosec)


def _normalized(q: FloatArray, what: str) -> FloatArray:
    norm = float(np.linalg.norm(q))
    if not np.isfinite(norm) or norm < 1e-9:
        raise GeometryError(f"{what} quaternion has zero or non-finite norm: {q.tolist()}")
    return q / norm


def matrix_from_quat_xyzw(quat_xyzw: Sequence[float] | FloatArray) -> FloatArray:
    """Unit quaternion (x, y, z, w) -> rotation matrix (3, 3). Normalises the input."""
    x, y, z, w = _normalized(np.asarray(quat_xyzw, dtype=np.float64).reshape(4), "xyzw")
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_xyzw_from_matrix(rotation: FloatArray) -> FloatArray:
    """Rotation matrix (3, 3) -> unit quaternion (x, y, z, w) with w >= 0."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = np.array(
            [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
        )
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array(
            [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
        )
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array(
            [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
        )
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array(
            [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
        )
    q = q / np.linalg.norm(q)
    return np.asarray(-q if q[3] < 0 else q, dtype=np.float64)


def quat_wxyz_from_xyzw(quat_xyzw: Sequence[float] | FloatArray) -> FloatArray:
    x, y, z, w = np.asarray(quat_xyzw, dtype=np.float64).reshape(4)
    return np.array([w, x, y, z])


def quat_xyzw_from_wxyz(quat_wxyz: Sequence[float] | FloatArray) -> FloatArray:
    w, x, y, z = np.asarray(quat_wxyz, dtype=np.float64).reshape(4)
    return np.array([x, y, z, w])


def rotation_angle_deg(rotation: FloatArray) -> float:
    """Angle (degrees) of a rotation matrix (3, 3); robust near 0 and 180."""
    cos = (np.trace(rotation) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def exp_so3(rotvec: FloatArray) -> FloatArray:
    """Rotation vector (3,) (axis * angle, radians) -> rotation matrix (3, 3)."""
    theta = float(np.linalg.norm(rotvec))
    if theta < 1e-12:
        k = np.asarray(rotvec, dtype=np.float64)
        return np.eye(3) + skew(k)
    k = np.asarray(rotvec, dtype=np.float64) / theta
    kx = skew(k)
    return np.asarray(np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * (kx @ kx))


def log_so3(rotation: FloatArray) -> FloatArray:
    """Rotation matrix (3, 3) -> rotation vector (3,) (radians)."""
    q = quat_xyzw_from_matrix(rotation)
    xyz, w = q[:3], q[3]
    s = float(np.linalg.norm(xyz))
    if s < 1e-12:
        return 2.0 * xyz
    angle = 2.0 * float(np.arctan2(s, w))
    return np.asarray(xyz / s * angle, dtype=np.float64)


def skew(v: FloatArray) -> FloatArray:
    x, y, z = np.asarray(v, dtype=np.float64).reshape(3)
    return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])


@dataclass(frozen=True)
class Pose:
    """A rigid transform ``a_from_b``: ``p_a = rotation @ p_b + translation``.

    The variable holding it says the direction (``world_from_cam``, ``cam_from_world``).
    """

    rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    translation: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        rot = np.asarray(self.rotation, dtype=np.float64).reshape(3, 3)
        trans = np.asarray(self.translation, dtype=np.float64).reshape(3)
        if not (np.all(np.isfinite(rot)) and np.all(np.isfinite(trans))):
            raise GeometryError("pose has non-finite values")
        object.__setattr__(self, "rotation", rot)
        object.__setattr__(self, "translation", trans)

    @staticmethod
    def identity() -> Pose:
        return Pose()

    @staticmethod
    def from_quat_xyzw(
        quat_xyzw: Sequence[float] | FloatArray, translation_xyz: Sequence[float] | FloatArray
    ) -> Pose:
        return Pose(matrix_from_quat_xyzw(quat_xyzw), np.asarray(translation_xyz, dtype=np.float64))

    @staticmethod
    def from_quat_wxyz(
        quat_wxyz: Sequence[float] | FloatArray, translation_xyz: Sequence[float] | FloatArray
    ) -> Pose:
        return Pose.from_quat_xyzw(quat_xyzw_from_wxyz(quat_wxyz), translation_xyz)

    @staticmethod
    def from_matrix(matrix: FloatArray) -> Pose:
        """From a homogeneous matrix (4, 4) or (3, 4)."""
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape not in ((4, 4), (3, 4)):
            raise GeometryError(f"expected a 4x4 or 3x4 matrix, got shape {m.shape}")
        return Pose(m[:3, :3], m[:3, 3])

    @property
    def quat_xyzw(self) -> FloatArray:
        return quat_xyzw_from_matrix(self.rotation)

    @property
    def quat_wxyz(self) -> FloatArray:
        return quat_wxyz_from_xyzw(self.quat_xyzw)

    @property
    def matrix(self) -> FloatArray:
        """Homogeneous matrix (4, 4)."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation
        return m

    def inverse(self) -> Pose:
        rot_t = self.rotation.T
        return Pose(rot_t, -rot_t @ self.translation)

    def __matmul__(self, other: Pose) -> Pose:
        return Pose(self.rotation @ other.rotation, self.rotation @ other.translation + self.translation)

    def transform(self, points: FloatArray) -> FloatArray:
        """Apply to points (N, 3) -> (N, 3)."""
        pts = np.asarray(points, dtype=np.float64)
        return pts @ self.rotation.T + self.translation

    def to_pycolmap(self) -> Any:
        """As a ``pycolmap.Rigid3d`` (same direction as this pose)."""
        import pycolmap

        return pycolmap.Rigid3d(pycolmap.Rotation3d(self.quat_xyzw), self.translation)

    @staticmethod
    def from_pycolmap(rigid: Any) -> Pose:
        """From a ``pycolmap.Rigid3d`` (its ``rotation.quat`` is xyzw)."""
        return Pose.from_quat_xyzw(np.asarray(rigid.rotation.quat), np.asarray(rigid.translation))

    def interpolate(self, other: Pose, alpha: float) -> Pose:
        """Geodesic interpolation: ``alpha = 0`` gives self, ``1`` gives other."""
        delta = self.rotation.T @ other.rotation
        rot = self.rotation @ exp_so3(alpha * log_so3(delta))
        trans = (1.0 - alpha) * self.translation + alpha * other.translation
        return Pose(rot, trans)


#: COLMAP pixel coordinates minus OpenCV/ROS/hloc pixel coordinates of the same point.
COLMAP_PIXEL_OFFSET = 0.5


def colmap_from_opencv_pixels(pixels: FloatArray) -> FloatArray:
    """Pixels (N, 2), OpenCV convention -> COLMAP convention (top-left pixel centre at 0.5)."""
    return np.asarray(pixels, dtype=np.float64) + COLMAP_PIXEL_OFFSET


def opencv_from_colmap_pixels(pixels: FloatArray) -> FloatArray:
    """Pixels (N, 2), COLMAP convention -> OpenCV convention (top-left pixel centre at 0)."""
    return np.asarray(pixels, dtype=np.float64) - COLMAP_PIXEL_OFFSET


def translation_error(a: Pose, b: Pose) -> float:
    """Distance (m) between the two poses' translations."""
    return float(np.linalg.norm(a.translation - b.translation))


def angle_between_deg(a: FloatArray, b: FloatArray) -> float:
    """Angle (degrees) between two directions (3,), either length."""
    cos = float(a @ b) / (float(np.linalg.norm(a)) * float(np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def rotation_error_deg(a: Pose, b: Pose) -> float:
    """Angle (degrees) of ``a.rotation^T b.rotation``; a quaternion and its negation agree."""
    return rotation_angle_deg(a.rotation.T @ b.rotation)


# --- camera models -----------------------------------------------------------------------

#: Distortion models logproc understands, in ROS ``camera_info`` naming. ``plumb_bob`` and
#: ``rational_polynomial`` use OpenCV's coefficient order (k1 k2 p1 p2 k3 [k4 k5 k6]).
DISTORTION_MODELS = ("none", "plumb_bob", "rational_polynomial", "equidistant")


@dataclass(frozen=True)
class Camera:
    """A pinhole camera with optional distortion, OpenCV optical axes.

    ``distortion`` holds the ROS ``D`` coefficients for ``distortion_model``.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion_model: str = "none"
    distortion: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise GeometryError(f"camera size must be positive, got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise GeometryError(f"focal lengths must be positive, got fx={self.fx} fy={self.fy}")
        if self.distortion_model not in DISTORTION_MODELS:
            raise GeometryError(
                f"unknown distortion model {self.distortion_model!r}",
                hint=f"use one of {', '.join(DISTORTION_MODELS)}",
            )
        object.__setattr__(self, "distortion", tuple(float(d) for d in self.distortion))

    @property
    def K(self) -> FloatArray:
        """Intrinsic matrix (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        return self.distortion_model != "none" and any(abs(d) > 0 for d in self.distortion)

    def scaled(self, sx: float, sy: float | None = None) -> Camera:
        """The camera of an image resized by (sx, sy); pixel centres kept (``c' = (c+0.5)s-0.5``)."""
        sy = sx if sy is None else sy
        return Camera(
            width=round(self.width * sx),
            height=round(self.height * sy),
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
            distortion_model=self.distortion_model,
            distortion=self.distortion,
        )

    def to_pycolmap(self, camera_id: int = 1) -> Any:
        """As a ``pycolmap.Camera``: PINHOLE, or OPENCV / FULL_OPENCV / OPENCV_FISHEYE.

        COLMAP puts the centre of the top-left pixel at (0.5, 0.5); ROS, OpenCV, hloc's feature
        files and logproc at (0, 0). The principal point is shifted by +0.5 here, and keypoints
        handed to pycolmap go through :func:`colmap_from_opencv_pixels`: the reconstruction is
        then right for COLMAP's own tools too.
        """
        import pycolmap

        cx, cy = self.cx + COLMAP_PIXEL_OFFSET, self.cy + COLMAP_PIXEL_OFFSET
        d = list(self.distortion) + [0.0] * 8
        if not self.has_distortion:
            model, params = "PINHOLE", [self.fx, self.fy, cx, cy]
        elif self.distortion_model == "plumb_bob" and abs(d[4]) < 1e-12:
            model, params = "OPENCV", [self.fx, self.fy, cx, cy, d[0], d[1], d[2], d[3]]
        elif self.distortion_model in ("plumb_bob", "rational_polynomial"):
            model = "FULL_OPENCV"
            params = [self.fx, self.fy, cx, cy, d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7]]
        else:  # equidistant (k1..k4)
            model, params = "OPENCV_FISHEYE", [self.fx, self.fy, cx, cy, d[0], d[1], d[2], d[3]]
        return pycolmap.Camera(
            model=model, width=self.width, height=self.height, params=params, camera_id=camera_id
        )

    def project(self, cam_from_world: Pose, points_world: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Project world points (N, 3) -> pixels (N, 2) and depths (N,), ignoring distortion."""
        pts = cam_from_world.transform(points_world)
        z = pts[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack(
                [self.fx * pts[:, 0] / z + self.cx, self.fy * pts[:, 1] / z + self.cy], axis=1
            )
        return uv, z

    def undistort_points(self, pixels: FloatArray) -> FloatArray:
        """Distorted pixels (N, 2) -> undistorted pixels (N, 2) of the same K."""
        if not self.has_distortion or len(pixels) == 0:
            return np.asarray(pixels, dtype=np.float64)
        import cv2

        pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        dist = np.asarray(self.distortion, dtype=np.float64)
        if self.distortion_model == "equidistant":
            out = cv2.fisheye.undistortPoints(pts, self.K, dist[:4], P=self.K)
        else:
            out = cv2.undistortPoints(pts, self.K, dist, P=self.K)
        return np.asarray(out, dtype=np.float64).reshape(-1, 2)
