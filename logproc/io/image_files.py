"""Frames kept as image files beside a map or a mission cache (JPEG, written atomically)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from logproc.errors import RecordingError
from logproc.files import write_atomic

Image = NDArray[np.uint8]


def save_image(path: Path, image: Image) -> None:
    """Keep ``image`` (H, W, 3) RGB as the JPEG ``path`` (quality 95; atomic)."""
    import cv2

    if path.is_file():
        return
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
    if not ok:
        raise RecordingError("cannot encode a frame for the plane stage", path=path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, data.tobytes())


def load_image(path: Path) -> Image:
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise RecordingError(
            "cannot read a kept frame image", path=path, hint="run again with --overwrite to rebuild the caches"
        )
    return np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
