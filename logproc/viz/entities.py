"""The entity-path hierarchy of a logproc Rerun recording, and the conventions it uses.

Nothing here imports rerun: the tree, colours and pixel convention are plain data, so the
read-back checks (tests, ``benchmarks/viz_check.py``) and the logger share one definition.

Entity tree (``/`` is the map frame, id ``map``)::

    world                              ViewCoordinates (static): which map axis is up
    world/map/points                   Points3D (static): reconstruction points, their colours
    world/map/cameras                  Points3D (static): map camera centres
    world/map/path                     LineStrips3D (static): the map camera path
    world/mission/camera               Transform3D world_from_cam, per localized frame
    world/mission/camera/image         Pinhole (OpenCV axes: RDF) + the mission image
    world/mission/camera/image/keypoints   Points2D: all keypoints of the frame
    world/mission/camera/image/inliers     Points2D: keypoints that are PnP inliers
    world/mission/matches              LineStrips3D: camera centre -> matched 3-D map points
    world/trajectory                   AnnotationContext (static): status -> label, colour
    world/trajectory/points            Points3D (static): estimated positions, class = status
    world/trajectory/path              LineStrips3D (static): runs of consecutive localized frames
    world/trajectory/failed            Points3D (static): failed frames, drawn between neighbours
    world/ground_truth/path            LineStrips3D (static)
    world/ground_truth/points          Points3D (static)
    images/enhanced                    the enhanced image (2-D), beside the raw one
    images/enhanced/keypoints          Points2D: the same keypoints on the enhanced image
    imu/accel                          Scalars x y z (m/s², gravity included), log_time only
    imu/gyro                           Scalars x y z (rad/s), log_time only
    stats/inliers                      Scalars per frame
    stats/matches                      Scalars per frame
    stats/status                       Scalars per frame: status code (0 failed .. 3 refined)
    status                             TextLog per frame: "frame 12: anchor, 83 inliers"
    events                             TextLog (WARN) per failed stretch, at its first frame

Time: every non-static row is on the ``log_time`` timeline (timestamp, integer ns from the
recording, never the wall clock); frame-wise rows are also on the ``frame`` sequence
(``Frame.index`` / ``LocalizationResult.frame_index``). IMU rows have no frame index.

Pixels: logproc (OpenCV, ROS, hloc) puts the centre of the top-left pixel at (0, 0); Rerun's
2-D space puts it at (0.5, 0.5) (rerun-io/rerun#3896), the same shift as COLMAP's. Keypoints
and the pinhole's principal point go through :func:`rerun_from_opencv_pixels`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from logproc.geometry import COLMAP_PIXEL_OFFSET, FloatArray, Pose
from logproc.records import LocalizationStatus

WORLD = "world"
MAP_POINTS = "world/map/points"
MAP_CAMERAS = "world/map/cameras"
MAP_PATH = "world/map/path"
CAMERA = "world/mission/camera"
IMAGE = "world/mission/camera/image"
KEYPOINTS = "world/mission/camera/image/keypoints"
INLIERS = "world/mission/camera/image/inliers"
MATCHES = "world/mission/matches"
TRAJECTORY = "world/trajectory"
TRAJECTORY_POINTS = "world/trajectory/points"
TRAJECTORY_PATH = "world/trajectory/path"
TRAJECTORY_FAILED = "world/trajectory/failed"
GT_PATH = "world/ground_truth/path"
GT_POINTS = "world/ground_truth/points"
ENHANCED = "images/enhanced"
ENHANCED_KEYPOINTS = "images/enhanced/keypoints"
IMU_ACCEL = "imu/accel"
IMU_GYRO = "imu/gyro"
STATS_INLIERS = "stats/inliers"
STATS_MATCHES = "stats/matches"
STATS_STATUS = "stats/status"
STATUS_LOG = "status"
EVENTS = "events"

#: Timeline names.
LOG_TIME = "log_time"
FRAME = "frame"

RGB = tuple[int, int, int]

#: Status colours (and legend labels, through the AnnotationContext on ``world/trajectory``).
STATUS_COLORS: dict[LocalizationStatus, RGB] = {
    LocalizationStatus.ANCHOR: (46, 204, 64),  # green: found against the map directly
    LocalizationStatus.TEMPORAL: (0, 116, 217),  # blue: through anchors nearby in time
    LocalizationStatus.REFINED: (255, 133, 27),  # orange: registered by test-time SfM
    LocalizationStatus.FAILED: (255, 40, 40),  # red: no pose
}
MAP_PATH_COLOR: RGB = (170, 170, 170)
TRAJECTORY_PATH_COLOR: RGB = (220, 220, 220)
GT_COLOR: RGB = (255, 0, 255)
KEYPOINT_COLOR: RGB = (255, 220, 0)
INLIER_COLOR: RGB = (46, 204, 64)
MATCH_COLOR: RGB = (46, 204, 64)
#: A map without colours (e.g. a reconstruction whose colours were never extracted).
DEFAULT_POINT_COLOR: RGB = (200, 200, 200)

#: IMU series names, in the column order of ``angular_velocity_xyz`` / ``linear_acceleration_xyz``.
AXIS_NAMES = ("x", "y", "z")

#: Up-axis choices for the map frame, in Rerun's ViewCoordinates spelling (right-handed).
UP_AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
#: The ``rr.ViewCoordinates`` constant logged on ``world`` for each up axis.
UP_VIEW_COORDINATES = {
    "+x": "RIGHT_HAND_X_UP",
    "-x": "RIGHT_HAND_X_DOWN",
    "+y": "RIGHT_HAND_Y_UP",
    "-y": "RIGHT_HAND_Y_DOWN",
    "+z": "RIGHT_HAND_Z_UP",
    "-z": "RIGHT_HAND_Z_DOWN",
}


def rerun_from_opencv_pixels(pixels: FloatArray | NDArray[np.float32]) -> NDArray[np.float32]:
    """Pixels (N, 2), OpenCV convention -> Rerun's 2-D space (top-left pixel centre at 0.5)."""
    return (np.asarray(pixels, dtype=np.float64).reshape(-1, 2) + COLMAP_PIXEL_OFFSET).astype(
        np.float32
    )


def up_vector_from_cameras(world_from_cams: Sequence[Pose]) -> FloatArray | None:
    """The map's likely up direction (3,), from camera orientations; None without cameras.

    Cameras rarely roll: their x axes (OpenCV: right) are horizontal whether they look ahead,
    down (a survey) or anywhere between. Up is then the direction most orthogonal to all x
    axes (smallest eigenvector of their scatter). Its sign: for an upright camera ``-y`` is up,
    for a down-looking one ``-z`` is, and for a tilted one both lean up, so up agrees with
    the mean of ``-y - z``. When all cameras share one heading the x axes do not fix up: the
    cameras are then taken as upright (mean ``-y``, made orthogonal to x), which is wrong for
    a single-heading down-looking survey (pass the up axis then). Display only.
    """
    if not world_from_cams:
        return None
    rot = np.stack([pose.rotation for pose in world_from_cams])  # (N, 3, 3), columns = axes
    x_axes = rot[:, :, 0]
    hint = (-rot[:, :, 1] - rot[:, :, 2]).mean(axis=0)
    values, vectors = np.linalg.eigh(x_axes.T @ x_axes / len(x_axes))
    if values[1] - values[0] > 0.05:
        up = vectors[:, 0]
    else:
        x_mean = x_axes.mean(axis=0)
        x_mean /= max(float(np.linalg.norm(x_mean)), 1e-12)
        upright = -rot[:, :, 1].mean(axis=0)
        up = upright - (upright @ x_mean) * x_mean
    norm = float(np.linalg.norm(up))
    if norm < 1e-9:
        return None
    unit: NDArray[np.float64] = np.asarray(up / norm, dtype=np.float64)
    return -unit if float(unit @ hint) < 0 else unit


def up_axis_from_cameras(world_from_cams: Sequence[Pose]) -> str | None:
    """:func:`up_vector_from_cameras` snapped to the closest signed map axis (``"+z"``, ``"-y"``,
    ...), as Rerun's ViewCoordinates need; None without cameras."""
    up = up_vector_from_cameras(world_from_cams)
    if up is None:
        return None
    axis = int(np.argmax(np.abs(up)))
    return ("+" if up[axis] > 0 else "-") + "xyz"[axis]


def runs_of_localized(results_localized: Sequence[bool]) -> list[tuple[int, int]]:
    """``[start, stop)`` index ranges of consecutive True values (the trajectory's strips)."""
    runs: list[tuple[int, int]] = []
    start: int | None = None
    for i, ok in enumerate(results_localized):
        if ok and start is None:
            start = i
        elif not ok and start is not None:
            runs.append((start, i))
            start = None
    if start is not None:
        runs.append((start, len(results_localized)))
    return runs


def failed_marker_positions(
    stamps_ns: Sequence[int], positions_xyz: Sequence[FloatArray | None]
) -> FloatArray:
    """Where to draw failed frames (M, 3): interpolated in time between the localized neighbours.

    ``positions_xyz[i]`` is None for a failed frame. A failed frame before the first (after the
    last) localized one is drawn at that first (last) position; with no localized frame at all
    nothing can be drawn, and (0, 3) is returned. The marker is display only, never a pose.
    """
    known = [i for i, p in enumerate(positions_xyz) if p is not None]
    failed = [i for i, p in enumerate(positions_xyz) if p is None]
    if not known or not failed:
        return np.zeros((0, 3))
    # Relative to the first stamp in int64: ns since the epoch lose precision as float64.
    t_ref = int(min(stamps_ns))
    t_known = np.array([stamps_ns[i] - t_ref for i in known], dtype=np.int64).astype(np.float64)
    p_known = np.stack([np.asarray(positions_xyz[i], dtype=np.float64) for i in known])
    t_failed = np.array([stamps_ns[i] - t_ref for i in failed], dtype=np.int64).astype(np.float64)
    order = np.argsort(t_known, kind="stable")
    t_known, p_known = t_known[order], p_known[order]
    out = np.stack([np.interp(t_failed, t_known, p_known[:, k]) for k in range(3)], axis=1)
    return out
