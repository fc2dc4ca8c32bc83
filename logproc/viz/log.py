"""``RerunLogger``: what the pipeline (and ``logproc view``) hands records to.

Stages never import rerun: the pipeline passes logproc records (:mod:`logproc.records`) and
numpy arrays here, and only this module, :mod:`logproc.viz.rerun_session` (the stream, its sinks,
the logging primitives) and :mod:`logproc.viz.blueprint` talk to rerun.
The entity tree and its conventions are in :mod:`logproc.viz.entities`.

Conventions used below:
- Poses are ``world_from_cam`` (camera-to-map, :class:`logproc.geometry.Pose`). Rerun's
  ``Transform3D`` on an entity maps that entity's frame into its parent's, i.e. exactly
  ``world_from_cam`` when logged on ``world/mission/camera`` under ``world``.
- Quaternions go to Rerun as ``rr.Quaternion(xyzw=pose.quat_xyzw)``; the order is named, never
  reordered by hand.
- Camera axes are OpenCV's (x right, y down, z forward): ``rr.ViewCoordinates.RDF`` on the
  pinhole.
- Pixels are shifted by +0.5 into Rerun's 2-D space (:func:`entities.rerun_from_opencv_pixels`).
- Time: ``log_time`` (timestamp, ns) and ``frame`` (sequence) timelines from the records.
"""

from __future__ import annotations

from collections.abc import Sequence
from types import TracebackType

import numpy as np
from numpy.typing import NDArray

from logproc.errors import VizError
from logproc.geometry import Camera, FloatArray, Pose
from logproc.records import Frame, ImuSample, LocalizationResult, LocalizationStatus, PoseSample
from logproc.viz import entities as ent
from logproc.viz.blueprint import default_layout, to_rerun
from logproc.viz.rerun_session import RerunSession

#: At most this many match lines per frame (a frame can have thousands of inliers).
MAX_MATCH_LINES = 300


class RerunLogger(RerunSession):
    """Log a logproc run (map, mission frames, results, IMU, GT) to Rerun.

    Sinks: ``rrd_path`` (an .rrd file, written to a temporary name and renamed on
    :meth:`close`), ``spawn`` (start a viewer; ``memory_limit`` caps its memory, oldest data is
    dropped first) and/or ``connect`` (``host:port`` or URL of a running viewer, whose own
    ``--memory-limit`` applies). ``image_every`` logs every N-th image (by ``Frame.index``);
    poses and stats are logged for every frame. ``jpeg_quality`` compresses images (None:
    raw pixels, ~10x larger). ``world_up`` (``"+z"``, ``"-y"``, ...) fixes the 3-D view's up
    axis; by default it is guessed from the map cameras (:func:`entities.up_axis_from_cameras`).

    ``recording_id``: None gives a fresh random id per logger (an identifier, not data: Rerun's
    own default is one id per process, which would merge two loggers of one process, e.g.
    ``map`` then ``localize`` in ``run``, into one recording). Pass the same id to merge.
    """

    # --- the interface the pipeline calls --------------------------------------------------

    def log_map(
        self,
        points_xyz: FloatArray,
        colors_rgb: NDArray[np.uint8] | None,
        map_world_from_cam: Sequence[Pose],
        stamps_ns: Sequence[int] | None = None,
    ) -> None:
        """The map: points (N, 3) with colours (N, 3) uint8, and its camera path (static).

        Cameras are ordered by ``stamps_ns`` (when given) for the path.
        """
        import rerun as rr

        points = np.asarray(points_xyz, dtype=np.float64).reshape(-1, 3)
        if colors_rgb is None:
            colors = np.tile(np.array(ent.DEFAULT_POINT_COLOR, dtype=np.uint8), (len(points), 1))
        else:
            colors = np.asarray(colors_rgb, dtype=np.uint8).reshape(-1, 3)
            if len(colors) != len(points):
                raise VizError(f"{len(points)} map points but {len(colors)} colours")
        self.rec.log(
            ent.MAP_POINTS,
            rr.Points3D(points.astype(np.float32), colors=colors, radii=rr.Radius.ui_points(1.5)),
            static=True,
        )
        poses = list(map_world_from_cam)
        if stamps_ns is not None:
            if len(stamps_ns) != len(poses):
                raise VizError(f"{len(poses)} map cameras but {len(stamps_ns)} stamps")
            order = np.argsort(np.asarray(stamps_ns, dtype=np.int64), kind="stable")
            poses = [poses[i] for i in order]
        if poses:
            centres = np.stack([p.translation for p in poses]).astype(np.float32)
            self.rec.log(
                ent.MAP_CAMERAS,
                rr.Points3D(centres, colors=ent.MAP_PATH_COLOR, radii=rr.Radius.ui_points(3.0)),
                static=True,
            )
            self.rec.log(
                ent.MAP_PATH,
                rr.LineStrips3D([centres], colors=ent.MAP_PATH_COLOR, radii=rr.Radius.ui_points(1.0)),
                static=True,
            )
        if self.world_up is None:
            up = ent.up_axis_from_cameras(poses)
            if up is not None:
                self.world_up = up
                self._log_world_up(up)

    def log_frame(
        self,
        frame: Frame,
        result: LocalizationResult | None,
        *,
        keypoints_xy: FloatArray | None = None,
        inlier_keypoints_xy: FloatArray | None = None,
        enhanced: NDArray[np.uint8] | None = None,
        inlier_points_xyz: FloatArray | None = None,
    ) -> None:
        """One mission frame at its own time: camera pose, image, keypoints, inliers, status.

        ``keypoints_xy`` (N, 2) and ``inlier_keypoints_xy`` (M, 2) are OpenCV pixels of the
        image as given; ``inlier_points_xyz`` (M, 3) the map points they matched (drawn as
        lines from the camera centre). ``enhanced`` (H, W[, 3]) uint8 is shown beside the raw
        image. Images, keypoints and the enhanced image follow ``image_every``; the pose, the
        pinhole (coloured by status: red when the frame failed, left at the last pose) and the
        status line are logged for every frame.
        """
        import rerun as rr

        self._set_frame_time(frame.index, frame.log_time_ns)
        pose = self._log_pose(result)
        size_wh = (frame.width, frame.height)
        camera = frame.camera
        if camera is None:
            # Display only: a nominal ~53° field of view when the recording has no intrinsics.
            f = float(max(size_wh))
            camera = Camera(size_wh[0], size_wh[1], f, f, (size_wh[0] - 1) / 2, (size_wh[1] - 1) / 2)
        self._pinhole(camera, size_wh, self._status_color(result))

        if frame.index % self.image_every == 0:
            self.rec.log(ent.IMAGE, self._image(frame.image))
            if keypoints_xy is not None or inlier_keypoints_xy is not None:
                kp = np.zeros((0, 2)) if keypoints_xy is None else keypoints_xy
                inl = np.zeros((0, 2)) if inlier_keypoints_xy is None else inlier_keypoints_xy
                self.rec.log(
                    ent.KEYPOINTS,
                    rr.Points2D(
                        ent.rerun_from_opencv_pixels(kp),
                        colors=ent.KEYPOINT_COLOR,
                        radii=rr.Radius.ui_points(2.0),
                    ),
                )
                self.rec.log(
                    ent.INLIERS,
                    rr.Points2D(
                        ent.rerun_from_opencv_pixels(inl),
                        colors=ent.INLIER_COLOR,
                        radii=rr.Radius.ui_points(3.0),
                    ),
                )
                self._keypoints_shown = True
            elif self._keypoints_shown:
                # Do not leave the previous frame's keypoints on this image.
                self.rec.log(ent.KEYPOINTS, rr.Clear(recursive=False))
                self.rec.log(ent.INLIERS, rr.Clear(recursive=False))
                self._keypoints_shown = False
            if enhanced is not None:
                if not self._show_enhanced:
                    self._show_enhanced = True
                    self.rec.send_blueprint(
                        to_rerun(default_layout(show_enhanced=True)), make_active=True
                    )
                self.rec.log(ent.ENHANCED, self._image(np.asarray(enhanced, dtype=np.uint8)))
                if keypoints_xy is not None:
                    self.rec.log(
                        ent.ENHANCED_KEYPOINTS,
                        rr.Points2D(
                            ent.rerun_from_opencv_pixels(keypoints_xy),
                            colors=ent.KEYPOINT_COLOR,
                            radii=rr.Radius.ui_points(2.0),
                        ),
                    )

        self._log_matches(pose, inlier_points_xyz)
        self._log_status(result)

    def log_result(
        self,
        result: LocalizationResult,
        camera: Camera | None = None,
        *,
        inlier_points_xyz: FloatArray | None = None,
    ) -> None:
        """A result without its image (``logproc view`` without the mission images): the
        camera pose, its pinhole when ``camera`` is known, the match lines to
        ``inlier_points_xyz`` (M, 3) and the status line."""
        self._set_frame_time(result.frame_index, result.log_time_ns)
        pose = self._log_pose(result)
        if camera is not None:
            self._pinhole(camera, (camera.width, camera.height), self._status_color(result))
        self._log_matches(pose, inlier_points_xyz)
        self._log_status(result)

    def _log_matches(self, pose: Pose | None, inlier_points_xyz: FloatArray | None) -> None:
        """Lines from the camera centre to the matched map points (at most MAX_MATCH_LINES,
        spread over them); cleared on a frame without any."""
        import rerun as rr

        if pose is not None and inlier_points_xyz is not None and len(inlier_points_xyz):
            pts = np.asarray(inlier_points_xyz, dtype=np.float64).reshape(-1, 3)
            if len(pts) > MAX_MATCH_LINES:
                pts = pts[np.linspace(0, len(pts) - 1, MAX_MATCH_LINES).round().astype(int)]
            centre = np.broadcast_to(pose.translation, pts.shape)
            strips = np.stack([centre, pts], axis=1).astype(np.float32)  # (M, 2, 3)
            self.rec.log(
                ent.MATCHES,
                rr.LineStrips3D(strips, colors=ent.MATCH_COLOR, radii=rr.Radius.ui_points(0.5)),
            )
            self._matches_shown = True
        elif self._matches_shown:
            self.rec.log(ent.MATCHES, rr.Clear(recursive=False))
            self._matches_shown = False

    def log_trajectory(self, results: Sequence[LocalizationResult]) -> None:
        """The estimated trajectory (static): points classed by status, path, failed markers.

        Points carry the status code as class id (legend and colour from the AnnotationContext
        on ``world/trajectory``); the path is broken where frames failed; failed frames are
        marked between their localized neighbours (display only, see
        :func:`entities.failed_marker_positions`). Calling again replaces the previous one.
        """
        import rerun as rr

        ordered = sorted(results, key=lambda r: r.frame_index)
        positions = [None if r.world_from_cam is None else r.world_from_cam.translation for r in ordered]
        localized = [r for r in ordered if r.world_from_cam is not None]
        if localized:
            xyz = np.stack([r.world_from_cam.translation for r in localized if r.world_from_cam])
            self.rec.log(
                ent.TRAJECTORY_POINTS,
                rr.Points3D(
                    xyz.astype(np.float32),
                    class_ids=[r.status.code for r in localized],
                    labels=[f"#{r.frame_index} {r.status.value}" for r in localized],
                    show_labels=False,
                    radii=rr.Radius.ui_points(4.0),
                ),
                static=True,
            )
        runs = ent.runs_of_localized([p is not None for p in positions])
        strips = [
            np.stack([p for p in positions[a:b] if p is not None]).astype(np.float32)
            for a, b in runs
            if b - a >= 2
        ]
        self.rec.log(
            ent.TRAJECTORY_PATH,
            rr.LineStrips3D(strips, colors=ent.TRAJECTORY_PATH_COLOR, radii=rr.Radius.ui_points(1.5)),
            static=True,
        )
        failed = [r for r in ordered if r.world_from_cam is None]
        markers = ent.failed_marker_positions([r.stamp_ns for r in ordered], positions)
        if len(failed) and len(markers):
            self.rec.log(
                ent.TRAJECTORY_FAILED,
                rr.Points3D(
                    markers.astype(np.float32),
                    class_ids=[LocalizationStatus.FAILED.code] * len(failed),
                    labels=[f"#{r.frame_index} failed" for r in failed],
                    show_labels=False,
                    radii=rr.Radius.ui_points(6.0),
                ),
                static=True,
            )
        else:
            self.rec.log(ent.TRAJECTORY_FAILED, rr.Clear(recursive=False), static=True)

    def log_ground_truth(self, samples: Sequence[PoseSample]) -> None:
        """Ground-truth camera poses (``parent_from_child`` = world_from_cam): path + points."""
        import rerun as rr

        ordered = sorted(samples, key=lambda s: s.stamp_ns)
        if not ordered:
            return
        xyz = np.stack([s.parent_from_child.translation for s in ordered]).astype(np.float32)
        self.rec.log(
            ent.GT_POINTS,
            rr.Points3D(xyz, colors=ent.GT_COLOR, radii=rr.Radius.ui_points(2.5)),
            static=True,
        )
        self.rec.log(
            ent.GT_PATH,
            rr.LineStrips3D([xyz], colors=ent.GT_COLOR, radii=rr.Radius.ui_points(1.0)),
            static=True,
        )

    def log_imu(self, samples: Sequence[ImuSample]) -> None:
        """IMU accelerometer and gyroscope as x/y/z time series on ``log_time`` (bulk)."""
        import rerun as rr

        if not samples:
            return
        times = np.array([s.log_time_ns for s in samples], dtype=np.int64).astype("datetime64[ns]")
        accel = np.stack([np.asarray(s.linear_acceleration_xyz, dtype=np.float64) for s in samples])
        gyro = np.stack([np.asarray(s.angular_velocity_xyz, dtype=np.float64) for s in samples])
        rgb = [(230, 60, 60), (60, 180, 75), (60, 100, 230)]
        for path, values in ((ent.IMU_ACCEL, accel), (ent.IMU_GYRO, gyro)):
            self._style_series(path, ent.AXIS_NAMES, rgb)
            self.rec.send_columns(
                path,
                indexes=[rr.TimeColumn(ent.LOG_TIME, timestamp=times)],
                columns=rr.Scalars.columns(scalars=values),
            )

    def log_stats(self, results: Sequence[LocalizationResult]) -> None:
        """Per-frame inliers, matches and status code, on ``frame`` and ``log_time`` (bulk),
        and one ``events`` line per failed stretch at its start (what the output MCAP's
        ``/logproc/log`` says).

        Call it once with the final results (calling twice logs the frames twice).
        """
        import rerun as rr

        if not results:
            return
        self.log_events(results)
        ordered = sorted(results, key=lambda r: r.frame_index)
        indexes = [
            rr.TimeColumn(ent.FRAME, sequence=[r.frame_index for r in ordered]),
            rr.TimeColumn(
                ent.LOG_TIME,
                timestamp=np.array([r.log_time_ns for r in ordered], dtype=np.int64).astype(
                    "datetime64[ns]"
                ),
            ),
        ]
        series = (
            (ent.STATS_INLIERS, "inliers", [r.num_inliers for r in ordered]),
            (ent.STATS_MATCHES, "matches", [r.num_matches for r in ordered]),
            (ent.STATS_STATUS, "status (0 failed, 1 anchor, 2 temporal, 3 refined)",
             [r.status.code for r in ordered]),
        )
        for path, name, values in series:
            if path == ent.STATS_STATUS and path not in self._styled:
                self._styled.add(path)
                self.rec.log(path, rr.SeriesPoints(names=[name], marker_sizes=[3.0]), static=True)
            else:
                self._style_series(path, [name], [(200, 200, 200)])
            self.rec.send_columns(
                path, indexes=indexes, columns=rr.Scalars.columns(scalars=np.asarray(values, float))
            )

    def log_events(self, results: Sequence[LocalizationResult]) -> None:
        """A WARN line on ``events`` per failed stretch, at its first frame's time."""
        import rerun as rr

        from logproc.io.results import failed_stretches

        for stretch in failed_stretches(results):
            self._set_frame_time(stretch.first.frame_index, stretch.first.log_time_ns)
            self.rec.log(ent.EVENTS, rr.TextLog(stretch.text(), level="WARN"))

    def __enter__(self) -> RerunLogger:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
