"""Helpers of the eval tests: synthetic trajectories, TUM files and output recordings.

Everything is made here in tmp_path (no ../shared); recordings go through logproc's own
writer (:class:`logproc.io.RecordingWriter`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from logproc.eval.trajectory import Trajectory
from logproc.geometry import Pose, exp_so3, sec_text_from_ns
from logproc.records import LocalizationResult, LocalizationStatus

T0 = 1_700_086_400_000_000_000
DT = 100_000_000  # 10 Hz
N = 40
SCHEMA = Path(__file__).resolve().parents[1] / "schemas" / "LocalizationResult.msg"


def make_gt(n: int = N, seed: int = 0) -> Trajectory:
    """A camera on a 2 m circle in the x-y plane, looking outwards and wobbling (ns stamps)."""
    rng = np.random.default_rng(seed)
    poses = []
    for i in range(n):
        a = 2 * np.pi * i / n
        centre = np.array([2.0 * np.cos(a), 2.0 * np.sin(a), 0.3 + 0.05 * np.sin(3 * a)])
        # z forward = outwards, y down = -world z: a proper rotation (det +1).
        z = np.array([np.cos(a), np.sin(a), 0.0])
        y = np.array([0.0, 0.0, -1.0])
        x = np.cross(y, z)
        rot = np.stack([x, y, z], axis=1) @ exp_so3(rng.normal(0, 0.05, 3))
        poses.append(Pose(rot, centre))
    return Trajectory.from_poses([T0 + i * DT for i in range(n)], poses)


def poses_of(traj: Trajectory) -> list[Pose]:
    return [traj.pose(i) for i in range(len(traj))]


def write_tum(path: Path, stamps_ns: Sequence[int], poses: Sequence[Pose], *, negate: bool = False) -> Path:
    """TUM text (``t tx ty tz qx qy qz qw``); ``negate`` writes -q (the same rotation)."""
    lines = ["# timestamp_s tx ty tz qx qy qz qw"]
    for stamp, pose in zip(stamps_ns, poses, strict=True):
        q = -pose.quat_xyzw if negate else pose.quat_xyzw
        t = pose.translation
        lines.append(
            f"{sec_text_from_ns(int(stamp))} {t[0]:.9f} {t[1]:.9f} {t[2]:.9f} "
            f"{q[0]:.12f} {q[1]:.12f} {q[2]:.12f} {q[3]:.12f}"
        )
    path.write_text("\n".join(lines) + "\n")
    return path


def write_output_mcap(
    path: Path,
    results: Sequence[LocalizationResult],
    *,
    camera_pose: bool = True,
) -> Path:
    """An output recording: logproc's results writer (the contract), or with
    ``camera_pose=False`` one that holds only /logproc/localization."""
    from logproc.io import RecordingWriter, write_results

    if camera_pose:
        write_results(path, results)
        return path

    msgtype = "logproc/msg/LocalizationResult"
    with RecordingWriter(path, "mcap-ros2") as writer:
        writer.register_msgdef(msgtype, SCHEMA.read_text())
        t = writer.types
        for r in results:
            pose = r.world_from_cam or Pose.identity()
            q = pose.quat_xyzw
            p = pose.translation
            sec, nanosec = divmod(r.stamp_ns, 1_000_000_000)
            msg = t[msgtype](
                header=t["std_msgs/msg/Header"](
                    stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id="map"
                ),
                status=r.status.code,
                status_name=r.status.value,
                stage=r.stage,
                frame_index=r.frame_index,
                num_inliers=r.num_inliers,
                num_matches=r.num_matches,
                has_pose=r.world_from_cam is not None,
                pose=t["geometry_msgs/msg/Pose"](
                    position=t["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                    orientation=t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
                ),
                camera_frame_id=r.camera_frame_id,
                has_covariance=r.covariance is not None,
                covariance=np.asarray(r.covariance if r.covariance is not None else np.zeros(36)),
            )
            writer.write_ros("/logproc/localization", msgtype, msg, r.log_time_ns)
    return path


#: Status of frame i in :func:`make_results`: a repeating pattern with failures.
PATTERN = (
    LocalizationStatus.ANCHOR,
    LocalizationStatus.ANCHOR,
    LocalizationStatus.TEMPORAL,
    LocalizationStatus.REFINED,
    LocalizationStatus.FAILED,
)


def make_results(gt: Trajectory) -> list[LocalizationResult]:
    """One result per GT frame: exact poses, except failures (no pose) and temporal frames
    (0.2 m off, outside both default thresholds)."""
    out = []
    for i in range(len(gt)):
        status = PATTERN[i % len(PATTERN)]
        pose: Pose | None = gt.pose(i)
        if status is LocalizationStatus.FAILED:
            pose = None
        elif status is LocalizationStatus.TEMPORAL and pose is not None:
            pose = Pose(pose.rotation, pose.translation + np.array([0.2, 0.0, 0.0]))
        stamp = int(gt.stamps_ns[i])
        out.append(
            LocalizationResult(i, stamp, stamp, status, 80 if pose else 3, 100, "test", pose)
        )
    return out
