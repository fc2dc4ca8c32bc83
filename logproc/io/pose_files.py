"""Pose files: TUM, KITTI, COLMAP ``images.txt`` and CSV.

- TUM: ``t tx ty tz qx qy qz qw`` per line, ``world_from_cam``, ``t`` in seconds (written with
  exact nanoseconds, parsed exactly).
- KITTI: the 3x4 ``world_from_cam`` matrix row-major, 12 numbers per line; no times (an optional
  ``times`` file holds one time in seconds per line, as KITTI odometry does).
- COLMAP ``images.txt``: ``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`` with ``cam_from_world``
  (COLMAP's direction), each followed by an (empty) 2D-points line.
- CSV: ``stamp_ns,log_time_ns,frame_id,child_frame_id,tx,ty,tz,qx,qy,qz,qw`` (world_from_cam).

Every writer writes a temp file and renames it into place.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Literal

import numpy as np

from logproc import files
from logproc.errors import GeometryError, RecordingError, WriterError
from logproc.geometry import Pose, ns_from_sec, sec_text_from_ns
from logproc.records import PoseSample

PoseFileFormat = Literal["tum", "kitti", "colmap", "csv"]
POSE_FILE_FORMATS: tuple[str, ...] = ("tum", "kitti", "colmap", "csv")
CSV_HEADER = [
    "stamp_ns",
    "log_time_ns",
    "frame_id",
    "child_frame_id",
    "tx",
    "ty",
    "tz",
    "qx",
    "qy",
    "qz",
    "qw",
]


def parse_seconds(text: str) -> int:
    """Decimal seconds text -> integer ns, exactly (``"1700000000"``, ``"1.5"``, ``"1.7e9"``).

    Wraps :func:`logproc.geometry.ns_from_sec`, which needs a fractional part (it indexes the
    10th fractional digit) and has no exponent form.
    """
    t = text.strip()
    if not t or t.lower() in ("nan", "inf", "-inf", "+inf"):
        raise ValueError(f"not a time: {text!r}")
    if "e" in t.lower():
        return round(float(t) * 1e9)
    float(t)  # raises ValueError for non-numbers
    return ns_from_sec(t if "." in t else t + ".0")


def _num(value: float) -> str:
    return repr(float(value))  # shortest text that reads back to the same double


def _atomic_write(path: Path, text: str) -> None:
    try:
        files.write_atomic(path, text)
    except OSError as err:
        raise WriterError(f"cannot write: {err.strerror}", path=path) from err


def read_text_file(path: Path, what: str) -> str:
    """A UTF-8 text file's content; RecordingError naming it when it is not a readable
    regular file or not UTF-8."""
    path = Path(path)
    if path.exists() and not path.is_file():
        kind = "a folder" if path.is_dir() else "not a regular file"
        raise RecordingError(f"cannot read {what}: it is {kind}", path=path)
    try:
        return path.read_bytes().decode("utf-8")
    except OSError as err:
        raise RecordingError(f"cannot read {what}: {err.strerror or err}", path=path) from err
    except UnicodeDecodeError as err:
        raise RecordingError(
            f"{what} is not UTF-8 text (byte {err.start} is 0x{err.object[err.start]:02x})",
            path=path,
            hint="give a text file",
        ) from err


def _lines(path: Path) -> list[tuple[int, list[str]]]:
    text = read_text_file(path, "pose file")
    out = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            out.append((number, stripped.replace(",", " ").split()))
    return out


def _pose(path: Path, number: int, quat_xyzw: Sequence[str], xyz: Sequence[str]) -> Pose:
    try:
        return Pose.from_quat_xyzw([float(v) for v in quat_xyzw], [float(v) for v in xyz])
    except (ValueError, GeometryError) as err:
        text = err.message if isinstance(err, GeometryError) else str(err)
        raise RecordingError(f"line {number}: invalid pose ({text})", path=path) from err


# -- TUM -----------------------------------------------------------------------------------


def read_tum(
    path: str | Path, *, frame_id: str = "map", child_frame_id: str = "camera"
) -> list[PoseSample]:
    """TUM ``t tx ty tz qx qy qz qw`` -> pose samples (``log_time_ns`` = stamp)."""
    path = Path(path)
    out = []
    for number, fields in _lines(path):
        if len(fields) != 8:
            raise RecordingError(
                f"line {number}: expected 8 values (t tx ty tz qx qy qz qw), got {len(fields)}",
                path=path,
            )
        try:
            stamp = parse_seconds(fields[0])
        except ValueError as err:
            raise RecordingError(f"line {number}: bad time {fields[0]!r}", path=path) from err
        out.append(
            PoseSample(
                stamp,
                stamp,
                frame_id,
                child_frame_id,
                _pose(path, number, fields[4:8], fields[1:4]),
            )
        )
    return out


def write_tum(path: str | Path, samples: Iterable[PoseSample]) -> None:
    """Pose samples -> TUM (``parent_from_child``, i.e. world_from_cam for camera poses)."""
    lines = []
    for s in samples:
        p = s.parent_from_child
        values = [*p.translation, *p.quat_xyzw]
        lines.append(" ".join([sec_text_from_ns(s.stamp_ns), *(_num(v) for v in values)]))
    _atomic_write(Path(path), "".join(line + "\n" for line in lines))


# -- KITTI ---------------------------------------------------------------------------------


def write_kitti(
    path: str | Path, samples: Iterable[PoseSample], *, times_path: str | Path | None = None
) -> None:
    """Pose samples -> KITTI (3x4 row-major per line); times (seconds) to ``times_path``."""
    rows, times = [], []
    for s in samples:
        m = s.parent_from_child.matrix[:3, :]
        rows.append(" ".join(_num(v) for v in m.reshape(-1)))
        times.append(sec_text_from_ns(s.stamp_ns))
    _atomic_write(Path(path), "".join(r + "\n" for r in rows))
    if times_path is not None:
        _atomic_write(Path(times_path), "".join(t + "\n" for t in times))


def read_kitti(
    path: str | Path,
    *,
    times_path: str | Path | None = None,
    frame_id: str = "map",
    child_frame_id: str = "camera",
) -> list[PoseSample]:
    """KITTI poses; stamps from ``times_path`` or the line index (ns) when there is none."""
    path = Path(path)
    stamps: list[int] | None = None
    if times_path is not None:
        stamps = [parse_seconds(f[0]) for _, f in _lines(Path(times_path))]
    out = []
    rows = _lines(path)
    if stamps is not None and len(stamps) != len(rows):
        raise RecordingError(
            f"{len(rows)} poses but {len(stamps)} times in {times_path}", path=path
        )
    for k, (number, fields) in enumerate(rows):
        if len(fields) != 12:
            raise RecordingError(
                f"line {number}: expected 12 values (3x4 matrix), got {len(fields)}", path=path
            )
        try:
            pose = Pose.from_matrix(np.array([float(v) for v in fields]).reshape(3, 4))
        except (ValueError, GeometryError) as err:
            raise RecordingError(f"line {number}: invalid matrix", path=path) from err
        stamp = stamps[k] if stamps is not None else k
        out.append(PoseSample(stamp, stamp, frame_id, child_frame_id, pose))
    return out


# -- COLMAP --------------------------------------------------------------------------------


def write_colmap_images(
    path: str | Path,
    samples: Iterable[PoseSample],
    *,
    names: Sequence[str] | None = None,
    camera_id: int = 1,
) -> None:
    """Pose samples (world_from_cam) -> COLMAP ``images.txt`` (cam_from_world, quat wxyz).

    Image names default to the stamp in nanoseconds (``<stamp_ns>``).
    """
    buf = io.StringIO()
    buf.write("# Image list with two lines of data per image:\n")
    buf.write("#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n")
    buf.write("#   POINTS2D[] as (X, Y, POINT3D_ID)\n")
    for k, s in enumerate(samples):
        cam_from_world = s.parent_from_child.inverse()
        name = names[k] if names is not None else str(s.stamp_ns)
        values = [*cam_from_world.quat_wxyz, *cam_from_world.translation]
        buf.write(f"{k + 1} {' '.join(_num(v) for v in values)} {camera_id} {name}\n\n")
    _atomic_write(Path(path), buf.getvalue())


def read_colmap_images(path: str | Path, *, frame_id: str = "map") -> list[tuple[str, PoseSample]]:
    """COLMAP ``images.txt`` -> (name, world_from_cam sample); stamp = name if it is an integer."""
    path = Path(path)
    text = read_text_file(path, "COLMAP images file")
    out: list[tuple[str, PoseSample]] = []
    lines = text.splitlines()
    k = 0
    number = 0
    while k < len(lines):
        line = lines[k].strip()
        number = k + 1
        k += 1
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        if len(fields) < 10:
            raise RecordingError(
                f"line {number}: expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME", path=path
            )
        k += 1  # the POINTS2D line
        try:
            cam_from_world = Pose.from_quat_wxyz(
                [float(v) for v in fields[1:5]], [float(v) for v in fields[5:8]]
            )
        except (ValueError, GeometryError) as err:
            raise RecordingError(f"line {number}: invalid pose", path=path) from err
        name = " ".join(fields[9:])
        stamp = int(name) if name.isdigit() else len(out)
        out.append((name, PoseSample(stamp, stamp, frame_id, "camera", cam_from_world.inverse())))
    return out


# -- CSV -----------------------------------------------------------------------------------


def write_csv(path: str | Path, samples: Iterable[PoseSample]) -> None:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_HEADER)
    for s in samples:
        p = s.parent_from_child
        writer.writerow(
            [
                s.stamp_ns,
                s.log_time_ns,
                s.frame_id,
                s.child_frame_id,
                *(_num(v) for v in (*p.translation, *p.quat_xyzw)),
            ]
        )
    _atomic_write(Path(path), buf.getvalue())


def read_csv(path: str | Path) -> list[PoseSample]:
    path = Path(path)
    try:
        rows = list(csv.DictReader(io.StringIO(read_text_file(path, "CSV pose file"))))
    except csv.Error as err:
        raise RecordingError(f"not a valid CSV file: {err}", path=path) from err
    out = []
    for number, row in enumerate(rows, start=2):
        try:
            stamp = int(row["stamp_ns"])
            log_time = int(row.get("log_time_ns") or stamp)
            q = [row["qx"], row["qy"], row["qz"], row["qw"]]
            t = [row["tx"], row["ty"], row["tz"]]
        except (KeyError, ValueError, TypeError) as err:
            raise RecordingError(
                f"line {number}: expected columns {','.join(CSV_HEADER)}", path=path
            ) from err
        out.append(
            PoseSample(
                stamp,
                log_time,
                row.get("frame_id", "map"),
                row.get("child_frame_id", ""),
                _pose(path, number, q, t),
            )
        )
    return out


def write_poses(path: str | Path, samples: Sequence[PoseSample], fmt: PoseFileFormat) -> None:
    """Write in one of :data:`POSE_FILE_FORMATS` (KITTI also writes ``<path>.times.txt``)."""
    if fmt == "tum":
        write_tum(path, samples)
    elif fmt == "kitti":
        write_kitti(path, samples, times_path=Path(f"{path}.times.txt"))
    elif fmt == "colmap":
        write_colmap_images(path, samples)
    elif fmt == "csv":
        write_csv(path, samples)
    else:
        raise WriterError(
            f"unknown pose file format {fmt!r}",
            path=path,
            hint=f"use one of {', '.join(POSE_FILE_FORMATS)}",
        )
