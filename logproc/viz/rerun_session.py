"""The Rerun recording stream of a :class:`~logproc.viz.log.RerunLogger` and its sinks (.rrd
file, spawned or connected viewer), and the primitives it logs with: times, images, pinholes,
poses, status lines (conventions: :mod:`logproc.viz.log`)."""

from __future__ import annotations

import contextlib
import re
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from logproc import __version__, files
from logproc.errors import VizError
from logproc.geometry import Camera, Pose
from logproc.records import LocalizationResult, LocalizationStatus
from logproc.viz import entities as ent
from logproc.viz.blueprint import default_layout, to_rerun

_MEMORY_LIMIT = re.compile(r"^\s*\d+(\.\d+)?\s*(%|B|[KMGT]i?B)\s*$", re.IGNORECASE)


def check_memory_limit(text: str) -> str:
    """Validate a viewer memory limit (``"2GB"``, ``"512MiB"``, ``"50%"``) and return it."""
    if not _MEMORY_LIMIT.match(text):
        raise VizError(
            f"invalid memory limit {text!r}",
            hint="give a size such as 2GB, 512MiB or 50% (of the system's memory)",
        )
    return text.strip().replace(" ", "")


def grpc_url(address: str) -> str:
    """``host:port`` (or a full ``rerun+http://.../proxy`` URL) -> Rerun's gRPC proxy URL."""
    if "://" in address:
        return address
    if ":" not in address:
        address += ":9876"
    return f"rerun+http://{address}/proxy"


def _ns(ns: int) -> np.datetime64:
    return np.datetime64(int(ns), "ns")


class RerunSession:
    """One Rerun recording stream with its sinks; :class:`~logproc.viz.log.RerunLogger` (which
    documents the constructor's arguments) adds what the pipeline logs."""

    def __init__(
        self,
        *,
        application_id: str = "logproc",
        rrd_path: str | Path | None = None,
        spawn: bool = False,
        connect: str | None = None,
        memory_limit: str | None = None,
        image_every: int = 1,
        jpeg_quality: int | None = 85,
        world_up: str | None = None,
        show_enhanced: bool = False,
        recording_id: str | None = None,
        recording_name: str | None = None,
        properties: dict[str, str | int | float] | None = None,
    ) -> None:
        import rerun as rr

        if image_every < 1:
            raise VizError(f"image_every must be >= 1, got {image_every}", hint="use 1 for every image")
        if jpeg_quality is not None and not 1 <= jpeg_quality <= 100:
            raise VizError(f"jpeg_quality must be in 1..100, got {jpeg_quality}")
        if world_up is not None and world_up not in ent.UP_AXES:
            raise VizError(f"unknown up axis {world_up!r}", hint=f"use one of {', '.join(ent.UP_AXES)}")
        if rrd_path is None and not spawn and connect is None:
            raise VizError(
                "the Rerun logger has no sink", hint="give an .rrd path, spawn=True or connect=ADDRESS"
            )
        self.image_every = image_every
        self.jpeg_quality = jpeg_quality
        self.world_up = world_up
        self.memory_limit = None if memory_limit is None else check_memory_limit(memory_limit)
        self._show_enhanced = show_enhanced
        self._closed = False
        self._last_pinhole: tuple[Camera, tuple[int, int], ent.RGB] | None = None
        self._keypoints_shown = False
        self._matches_shown = False
        self._styled: set[str] = set()
        self.rrd_path = None if rrd_path is None else Path(rrd_path)
        self._tmp_path: Path | None = None

        # send_properties=False: no wall-clock start time in the recording. Rerun's own
        # automatic timelines are off too: its "log_time" is the wall clock at logging and would
        # overwrite ours (the recording's MCAP log_time); "log_tick" is noise.
        self.rec = rr.RecordingStream(
            application_id,
            recording_id=recording_id if recording_id is not None else uuid.uuid4(),
            send_properties=False,
        )
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        blueprint = to_rerun(default_layout(show_enhanced=show_enhanced))
        sinks: list[Any] = []
        if self.rrd_path is not None:
            if not self.rrd_path.parent.is_dir():
                raise VizError(
                    "the folder of the .rrd file does not exist",
                    path=self.rrd_path,
                    hint="create the folder or pick another path",
                )
            self._tmp_path = self.rrd_path.with_name(f".{self.rrd_path.name}.part")
            sinks.append(rr.FileSink(str(self._tmp_path)))
        if spawn:
            port = 9876
            try:
                self.rec.spawn(
                    port=port, connect=False, memory_limit=self.memory_limit or "75%"
                )
            except Exception as err:  # rerun raises plain exceptions (no viewer binary, ...)
                raise VizError(
                    f"cannot spawn the Rerun viewer: {err}",
                    hint="install rerun-sdk with its viewer, or use --rrd FILE / --connect ADDR",
                ) from err
            sinks.append(rr.GrpcSink(grpc_url(f"127.0.0.1:{port}")))
        if connect is not None:
            sinks.append(rr.GrpcSink(grpc_url(connect)))
        try:
            self.rec.set_sinks(*sinks, default_blueprint=blueprint)
        except Exception as err:
            raise VizError(f"cannot open the Rerun sinks: {err}", path=self.rrd_path) from err
        if recording_name:
            self.rec.send_recording_name(recording_name)
        props: dict[str, str | int | float] = {
            "logproc_version": __version__,
            "image_every": image_every,
            "jpeg_quality": -1 if jpeg_quality is None else jpeg_quality,
        }
        props.update(properties or {})
        self.rec.send_property("logproc", rr.AnyValues(drop_untyped_nones=True, **props))
        self.rec.log(ent.TRAJECTORY, self._status_context(), static=True)
        if world_up is not None:
            self._log_world_up(world_up)

    def close(self) -> None:
        """Flush, close the sinks and move the .rrd into place. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self.rec.flush()
            self.rec.disconnect()
        except Exception as err:
            raise VizError(f"cannot finish the Rerun recording: {err}", path=self.rrd_path) from err
        if self._tmp_path is not None and self.rrd_path is not None:
            files.install(self._tmp_path, self.rrd_path)  # a device or pipe is written, not replaced

    def abort(self) -> None:
        """Close without keeping a partial .rrd (after an error)."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            self.rec.disconnect()
        if self._tmp_path is not None:
            self._tmp_path.unlink(missing_ok=True)

    # --- helpers -------------------------------------------------------------------------

    def _status_context(self) -> Any:
        import rerun as rr

        return rr.AnnotationContext(
            [(s.code, s.value, ent.STATUS_COLORS[s]) for s in LocalizationStatus]
        )

    def _log_world_up(self, up: str) -> None:
        import rerun as rr

        self.rec.log(ent.WORLD, getattr(rr.ViewCoordinates, ent.UP_VIEW_COORDINATES[up]), static=True)

    def _style_series(self, path: str, names: Sequence[str], colors: Sequence[ent.RGB]) -> None:
        import rerun as rr

        if path in self._styled:
            return
        self._styled.add(path)
        self.rec.log(path, rr.SeriesLines(names=list(names), colors=list(colors)), static=True)

    def _set_frame_time(self, frame_index: int, log_time_ns: int) -> None:
        self.rec.set_time(ent.FRAME, sequence=int(frame_index))
        self.rec.set_time(ent.LOG_TIME, timestamp=_ns(log_time_ns))

    def _image(self, image: NDArray[np.uint8]) -> Any:
        """Rerun archetype of an (H, W) or (H, W, 3) RGB uint8 image, JPEG-compressed if asked."""
        import rerun as rr

        if self.jpeg_quality is None:
            return rr.Image(image, color_model="L" if image.ndim == 2 else "RGB")
        import cv2

        bgr = image if image.ndim == 2 else np.ascontiguousarray(image[:, :, ::-1])
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            raise VizError(f"cannot JPEG-encode an image of shape {image.shape}")
        return rr.EncodedImage(contents=buf.tobytes(), media_type="image/jpeg")

    def _pinhole(self, camera: Camera, size_wh: tuple[int, int], color: ent.RGB) -> None:
        import rerun as rr

        key = (camera, size_wh, color)
        if self._last_pinhole == key:
            return
        self._last_pinhole = key
        if (camera.width, camera.height) != size_wh:
            # The image was resized after the intrinsics were read: scale them to match.
            camera = camera.scaled(size_wh[0] / camera.width, size_wh[1] / camera.height)
        principal = ent.rerun_from_opencv_pixels(np.array([[camera.cx, camera.cy]]))[0]
        self.rec.log(
            ent.IMAGE,
            rr.Pinhole(
                focal_length=[camera.fx, camera.fy],
                principal_point=principal,
                width=size_wh[0],
                height=size_wh[1],
                camera_xyz=rr.ViewCoordinates.RDF,  # OpenCV optical axes
                color=color,
            ),
        )

    def _status_color(self, result: LocalizationResult | None) -> ent.RGB:
        return ent.TRAJECTORY_PATH_COLOR if result is None else ent.STATUS_COLORS[result.status]

    def _log_pose(self, result: LocalizationResult | None) -> Pose | None:
        """The camera's world_from_cam, when the result has one (a failed frame keeps the last)."""
        import rerun as rr

        pose = None if result is None else result.world_from_cam
        if pose is not None:
            self.rec.log(
                ent.CAMERA,
                rr.Transform3D(
                    translation=pose.translation, quaternion=rr.Quaternion(xyzw=pose.quat_xyzw)
                ),
            )
        return pose

    def _log_status(self, result: LocalizationResult | None) -> None:
        import rerun as rr

        if result is None:
            return
        text = (
            f"frame {result.frame_index}: {result.status.value}, "
            f"{result.num_inliers}/{result.num_matches} inliers ({result.stage})"
        )
        level = "WARN" if result.status is LocalizationStatus.FAILED else "INFO"
        self.rec.log(ent.STATUS_LOG, rr.TextLog(text, level=level))
