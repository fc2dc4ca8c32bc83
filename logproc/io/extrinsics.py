"""Extrinsics: where a sensor sits on the robot, as ``body_from_cam`` (a point in the camera's
optical frame -> the body frame; TF's ``parent_from_child`` with parent = body, child = camera).

Two of them matter to a recording:

- the map poses' extrinsic (``ReadOptions.extrinsic``, ``--extrinsic``): a pose topic or pose
  file that gives ``world_from_body`` becomes ``world_from_cam = world_from_body @ body_from_cam``;
- the IMU's (``ReadOptions.imu_extrinsic``, ``--imu-extrinsic``): ``imu_from_cam``, whose
  rotation turns IMU vectors into the camera's axes.

Each is an :class:`Extrinsic`: ``auto`` (the default: the recording's ``/tf_static`` chain
between the two frames, when their names differ), ``none`` (identity: the poses / the IMU axes
are the camera's), ``tf:FRAME`` (``/tf_static`` from FRAME to the camera frame, for poses that
name no frame of their own, e.g. a ``PoseStamped`` of the body) or a file.

The file (YAML; JSON is accepted too, it is YAML), ``body_from_cam``::

    # body_from_cam: the camera's optical frame in the body frame
    translation_xyz: [-0.0216, -0.0647, 0.0098]   # metres: the camera's origin in the body frame
    quat_xyzw: [-0.0077, 0.0105, 0.7018, 0.7123]  # the camera's axes in the body frame
    parent_frame: imu0                             # optional, for the reader: the body frame
    child_frame: cam0                              # optional: the camera frame

Unknown keys are refused.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from logproc.errors import GeometryError, RecordingError
from logproc.geometry import Pose
from logproc.io.calibration import read_yaml_mapping

ExtrinsicMode = Literal["auto", "none", "tf", "file"]

EXTRINSIC_FORMAT = (
    "a YAML file with translation_xyz: [x, y, z] (metres) and quat_xyzw: [x, y, z, w] "
    "(body_from_cam; optional parent_frame, child_frame)"
)
_REQUIRED = ("translation_xyz", "quat_xyzw")
_OPTIONAL = ("parent_frame", "child_frame")


def is_keyword(value: str) -> bool:
    """Whether an extrinsic spec names a mode (``auto``, ``none``, ``tf:FRAME``), not a file."""
    text = value.strip()
    return text in ("auto", "none") or text.startswith("tf:")


@dataclass(frozen=True)
class Extrinsic:
    """How to find a ``body_from_cam`` transform (see the module doc). ``body_from_cam`` is
    the file's transform (``mode == "file"``), read when the spec is parsed."""

    mode: ExtrinsicMode = "auto"
    path: Path | None = None
    frame: str | None = None
    body_from_cam: Pose | None = field(default=None, compare=False, repr=False)

    @staticmethod
    def parse(value: str | Path | Extrinsic | None, what: str = "extrinsic") -> Extrinsic:
        """``None``/``"auto"``, ``"none"``, ``"tf:FRAME"``, or a file path (read now: a bad
        file is a RecordingError naming it). ``what`` names the option in errors."""
        if value is None:
            return Extrinsic()
        if isinstance(value, Extrinsic):
            return value
        if isinstance(value, str):
            text = value.strip()
            if text == "auto":
                return Extrinsic("auto")
            if text == "none":
                return Extrinsic("none")
            if text.startswith("tf:"):
                frame = text[3:].strip()
                if not frame:
                    raise RecordingError(f"{what} tf:FRAME needs a frame name, got {value!r}")
                return Extrinsic("tf", frame=frame)
        path = Path(value)
        return Extrinsic("file", path=path, body_from_cam=read_extrinsic(path, what))

    def describe(self) -> str:
        if self.mode == "file":
            return str(self.path)
        if self.mode == "tf":
            return f"tf:{self.frame}"
        return self.mode


def read_extrinsic(path: str | Path, what: str = "extrinsic") -> Pose:
    """``body_from_cam`` from an extrinsic file (see the module doc). RecordingError naming the
    file and the problem when it is unreadable or invalid."""
    path = Path(path)
    if not path.exists():
        raise RecordingError(
            f"{what} file not found", path=path, hint="give a file, auto, none or tf:FRAME"
        )
    doc = read_yaml_mapping(path, f"{what} file", EXTRINSIC_FORMAT)
    unknown = sorted(str(k) for k in doc if k not in (*_REQUIRED, *_OPTIONAL))
    if unknown:
        raise RecordingError(
            f"{what} file: unknown key(s) {', '.join(unknown)}",
            path=path,
            hint=f"valid keys: {', '.join((*_REQUIRED, *_OPTIONAL))}",
        )
    for key in _OPTIONAL:
        if key in doc and not isinstance(doc[key], str):
            raise RecordingError(f"{what} file: {key} must be a frame name (text)", path=path)
    translation = _numbers(doc, "translation_xyz", 3, path, what)
    quat_xyzw = _numbers(doc, "quat_xyzw", 4, path, what)
    try:
        return Pose.from_quat_xyzw(quat_xyzw, translation)
    except GeometryError as err:
        raise RecordingError(f"{what} file: {err.message}", path=path) from err


def _numbers(doc: dict[str, Any], key: str, n: int, path: Path, what: str) -> list[float]:
    value = doc.get(key)
    if value is None:
        raise RecordingError(f"{what} file: missing {key}", path=path, hint=EXTRINSIC_FORMAT)
    if not isinstance(value, list) or len(value) != n:
        raise RecordingError(
            f"{what} file: {key} needs a list of {n} numbers", path=path, hint=EXTRINSIC_FORMAT
        )
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
        raise RecordingError(f"{what} file: {key} has non-numeric values", path=path, hint=EXTRINSIC_FORMAT)
    out = [float(v) for v in value]
    if not all(abs(v) < float("inf") and v == v for v in out):
        raise RecordingError(f"{what} file: {key} has non-finite values", path=path)
    return out


def write_extrinsic(path: str | Path, body_from_cam: Pose, *, parent_frame: str = "", child_frame: str = "") -> None:
    """Write ``body_from_cam`` in the format :func:`read_extrinsic` reads."""
    doc: dict[str, Any] = {
        "translation_xyz": [float(v) for v in body_from_cam.translation],
        "quat_xyzw": [float(v) for v in body_from_cam.quat_xyzw],
    }
    if parent_frame:
        doc["parent_frame"] = parent_frame
    if child_frame:
        doc["child_frame"] = child_frame
    Path(path).write_text("# body_from_cam\n" + yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
