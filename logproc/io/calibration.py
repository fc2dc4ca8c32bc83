"""Calibration files: YAML in the ROS ``camera_info`` format (what ``camera_calibration`` writes).

```yaml
image_width: 640
image_height: 480
camera_name: camera
camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
distortion_model: plumb_bob          # plumb_bob | rational_polynomial | equidistant | none
distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}
rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}
projection_matrix: {rows: 3, cols: 4, data: [fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0]}
```
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from logproc import files
from logproc.errors import GeometryError, RecordingError
from logproc.geometry import Camera
from logproc.io.decode import camera_from_fields
from logproc.io.pose_files import read_text_file

CALIBRATION_HINT = (
    "give a YAML file in the ROS camera_info format: image_width, image_height, "
    "camera_matrix.data (9 values), distortion_model, distortion_coefficients.data"
)


def _matrix(doc: dict[str, Any], key: str, n: int, path: Path) -> list[float]:
    value = doc.get(key)
    data = value.get("data") if isinstance(value, dict) else value
    if not isinstance(data, list) or len(data) != n:
        raise RecordingError(
            f"calibration file: {key} needs {n} values in 'data'", path=path, hint=CALIBRATION_HINT
        )
    try:
        return [float(v) for v in data]
    except (TypeError, ValueError) as err:
        raise RecordingError(
            f"calibration file: {key} has non-numeric values", path=path, hint=CALIBRATION_HINT
        ) from err


def read_yaml_mapping(path: Path, what: str, hint: str) -> dict[str, Any]:
    """A YAML file holding one mapping; RecordingError naming the file, the line and the
    problem otherwise (``what`` names the file's role, ``hint`` how to fix it)."""
    text = read_text_file(path, what)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or "syntax error"
        raise RecordingError(f"{what} is not valid YAML{where}: {problem}", path=path, hint=hint) from err
    if not isinstance(doc, dict):
        raise RecordingError(f"{what} must hold a mapping, not {type(doc).__name__}", path=path, hint=hint)
    return doc


def read_calibration(path: str | Path) -> Camera:
    """A Camera from a ROS camera_info YAML file. RecordingError naming the file if invalid."""
    path = Path(path)
    doc = read_yaml_mapping(path, "calibration file", CALIBRATION_HINT)
    missing = [k for k in ("image_width", "image_height", "camera_matrix") if k not in doc]
    if missing:
        raise RecordingError(
            f"calibration file lacks {', '.join(missing)}", path=path, hint=CALIBRATION_HINT
        )
    k = _matrix(doc, "camera_matrix", 9, path)
    dist_doc = doc.get("distortion_coefficients", {"data": []})
    dist = dist_doc.get("data", []) if isinstance(dist_doc, dict) else dist_doc
    model = str(doc.get("distortion_model", "plumb_bob") or "plumb_bob")
    try:
        camera = camera_from_fields(
            int(doc["image_width"]),
            int(doc["image_height"]),
            k,
            model,
            [float(v) for v in dist or []],
        )
    except (GeometryError, TypeError, ValueError) as err:
        text = err.message if isinstance(err, GeometryError) else str(err)
        raise RecordingError(f"calibration file: {text}", path=path, hint=CALIBRATION_HINT) from err
    if camera is None:
        raise RecordingError("calibration file: camera_matrix has zero focal length", path=path)
    return camera


def write_calibration(path: str | Path, camera: Camera, *, camera_name: str = "camera") -> None:
    """Write a ROS camera_info YAML (temp file + rename)."""
    path = Path(path)
    model = camera.distortion_model
    dist = list(camera.distortion)
    if model == "none":
        model, dist = "plumb_bob", [0.0] * 5
    doc = {
        "image_width": camera.width,
        "image_height": camera.height,
        "camera_name": camera_name,
        "camera_matrix": {"rows": 3, "cols": 3, "data": [float(v) for v in camera.K.reshape(-1)]},
        "distortion_model": model,
        "distortion_coefficients": {"rows": 1, "cols": len(dist), "data": dist},
        "rectification_matrix": {"rows": 3, "cols": 3, "data": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]},
        "projection_matrix": {
            "rows": 3,
            "cols": 4,
            "data": [camera.fx, 0.0, camera.cx, 0.0, 0.0, camera.fy, camera.cy, 0.0, 0, 0, 1.0, 0],
        },
    }
    files.write_atomic(path, yaml.safe_dump(doc, sort_keys=False))
