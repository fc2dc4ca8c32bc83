"""The enhancer's training data: frames loaded from recordings, the random homography view
pairs drawn from them, and the noise each view gets."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

from logproc.errors import EnhanceError
from logproc.models.enhancer import DataIdentity, RecordingIdentity
from logproc.progress import Progress
from logproc.provenance import content_digest

if TYPE_CHECKING:
    from logproc.frontend.enhance.train import TrainConfig


Image = NDArray[np.uint8]


def _resize_longest(image: Image, size: int) -> Image:
    h, w = image.shape[:2]
    scale = size / max(h, w)
    if scale >= 1.0:
        return image
    new = (max(1, round(w * scale)), max(1, round(h * scale)))
    return np.asarray(cv2.resize(image, new, interpolation=cv2.INTER_AREA), dtype=np.uint8)


def load_training_frames(
    recordings: Sequence[str | Path],
    *,
    size: int,
    max_frames: int | None,
    quiet: bool = False,
) -> tuple[list[Image], DataIdentity]:
    """RGB frames of the recordings, resized to ``size`` (longest side), evenly subsampled to
    ``max_frames`` over all recordings; and the data's identity (paths, hashes, counts)."""
    from logproc.io import open_recording  # the io layer; imported only for training

    counts: list[int] = []
    for path in recordings:
        with open_recording(path) as rec:
            camera = rec.detected().camera
            counts.append(sum(t.count for t in rec.topics() if t.name == camera))
    total = sum(counts)
    if total == 0:
        raise EnhanceError(
            "no camera frames in the training recordings",
            path=recordings[0] if recordings else None,
            hint="pass a recording with an image topic",
        )
    keep = total if max_frames is None else min(total, max_frames)
    # evenly spaced global indices over the concatenated recordings
    wanted = set(np.linspace(0, total - 1, keep).round().astype(int).tolist())
    images: list[Image] = []
    identities: list[RecordingIdentity] = []
    offset = 0
    with Progress("enhancer: load frames", total=len(wanted), quiet=quiet) as progress:
        for path, count in zip(recordings, counts, strict=True):
            used = 0
            with open_recording(path) as rec:
                for frame in rec.frames():
                    if offset + frame.index in wanted:
                        images.append(_resize_longest(frame.rgb(), size))
                        used += 1
                        progress.advance()
            identities.append(RecordingIdentity(str(path), content_digest(Path(path)), used))
            offset += count
    return images, DataIdentity(tuple(identities), len(images))


def random_homography_pair(
    image: Image, crop: int, rng: np.random.Generator, config: TrainConfig
) -> tuple[Image, Image, NDArray[np.float64]]:
    """A crop of ``image`` and a random perspective view of the same area.

    Returns ``view0`` (S, S, 3), ``view1`` (S, S, 3) and ``H_1_from_0`` (3, 3) mapping view0
    pixels to view1 pixels (OpenCV pixel centres). view1 samples the full frame, so it has no
    black border while its source quadrilateral stays inside the frame.
    """
    h, w = image.shape[:2]
    s = crop
    c = (s - 1) / 2.0
    square = np.array([[0, 0], [s - 1, 0], [s - 1, s - 1], [0, s - 1]], dtype=np.float64)
    angle = math.radians(rng.uniform(-config.max_rotation_deg, config.max_rotation_deg))
    scale = math.exp(rng.uniform(-1.0, 1.0) * math.log1p(config.max_scale_change))
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    jitter = rng.uniform(-config.max_corner_shift, config.max_corner_shift, (4, 2)) * s
    quad = (square - c) @ rot.T * scale + jitter  # view1's corners in the frame, centred
    lo = np.maximum(c, -quad.min(axis=0))  # centre positions keeping both windows inside
    hi = np.array([w - 1, h - 1], dtype=np.float64) - np.maximum(c, quad.max(axis=0))
    centre = np.where(
        hi >= lo, lo + rng.uniform(0.0, 1.0, 2) * (hi - lo), (np.array([w - 1, h - 1]) / 2.0)
    )
    origin = np.clip(np.round(centre - c), 0, [max(w - s, 0), max(h - s, 0)]).astype(int)
    centre = origin + c
    view0 = np.ascontiguousarray(image[origin[1] : origin[1] + s, origin[0] : origin[0] + s])
    src_from_1 = cv2.getPerspectiveTransform(
        square.astype(np.float32), (quad + centre).astype(np.float32)
    )
    view1 = cv2.warpPerspective(
        image,
        src_from_1,
        (s, s),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
    )
    src_from_0 = np.array([[1, 0, origin[0]], [0, 1, origin[1]], [0, 0, 1]], dtype=np.float64)
    h_1_from_0 = np.linalg.inv(src_from_1) @ src_from_0
    return view0, np.asarray(view1, dtype=np.uint8), h_1_from_0 / h_1_from_0[2, 2]


def estimate_noise_std(image: Image) -> NDArray[np.float64]:
    """Per-channel std (C,) of the image's white noise, in [0, 1] units.

    Immerkaer's estimator (1996): the mean absolute response to a Laplacian-difference kernel
    that cancels locally linear signal, times sqrt(pi / 2) / 6. Texture inflates it a little.
    """
    kernel = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float64)
    pixels = image.astype(np.float64).reshape(*image.shape[:2], -1) / 255.0
    stds = []
    for channel in np.moveaxis(pixels, -1, 0):
        response = cv2.filter2D(channel, -1, kernel)[1:-1, 1:-1]  # valid part only
        stds.append(math.sqrt(math.pi / 2.0) * float(np.abs(response).mean()) / 6.0)
    return np.asarray(stds, np.float64)


def training_source(
    image: Image, config: TrainConfig, noise_std: NDArray[np.float64] | None = None
) -> tuple[Image, NDArray[np.float64]]:
    """What a frame's views are drawn from, and the std (C,) of the noise each view gets.

    Without ``resample_noise``: the frame itself and no noise beyond ``view_noise``. With it:
    the frame smoothed (``resample_blur``) and its estimated noise std (``noise_std`` when
    already estimated), so each view's noise is its own, as between real neighbouring frames.
    """
    channels = 1 if image.ndim == 2 else image.shape[2]
    if not config.resample_noise:
        return image, np.full(channels, config.view_noise)
    smoothed = np.asarray(cv2.GaussianBlur(image, (0, 0), config.resample_blur), np.uint8)
    own = estimate_noise_std(image) if noise_std is None else noise_std
    return smoothed, np.hypot(own, config.view_noise)
