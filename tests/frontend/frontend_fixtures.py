"""Images the front-end tests extract features from."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray


def textured_image(seed: int, width: int = 320, height: int = 240) -> NDArray[np.uint8]:
    """A seeded RGB uint8 image with blobs and edges at several scales (keypoints everywhere)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width), np.float32)
    for sigma in (1.5, 4.0, 10.0):
        img += cv2.GaussianBlur(rng.random((height, width)).astype(np.float32), (0, 0), sigma) * sigma
    img = (img - img.min()) / (img.max() - img.min()) * 255
    for _ in range(60):
        color = float(rng.integers(0, 256))
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        if rng.random() < 0.5:
            cv2.circle(img, (x, y), int(rng.integers(3, 20)), color, -1)
        else:
            w, h = (int(v) for v in rng.integers(4, 40, size=2))
            cv2.rectangle(img, (x, y), (x + w, y + h), color, -1)
    gray = np.clip(img, 0, 255).astype(np.uint8)
    return np.stack([gray, np.roll(gray, 3, axis=1), 255 - gray // 2], axis=2).astype(np.uint8)
