"""Fixtures of the enhancer model tests: a textured scene and a murky (underwater-like) view."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import torch
from numpy.typing import NDArray


@pytest.fixture(autouse=True)
def _few_threads() -> None:
    # the machine is shared: keep torch small and deterministic
    torch.set_num_threads(1)


def textured(height: int, width: int, seed: int = 0) -> NDArray[np.float32]:
    """(H, W, 3) float32 in [0, 1]: multi-octave noise with blobs and edges (matchable)."""
    import cv2

    rng = np.random.default_rng(seed)
    out = np.zeros((height, width, 3), np.float32)
    for octave in range(1, 6):
        cells = 2**octave
        coarse = rng.uniform(0, 1, (cells + 1, cells + 1, 3)).astype(np.float32)
        out += cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC) / octave
    for _ in range(40):
        centre = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        colour = tuple(float(c) for c in rng.uniform(0, 2.5, 3))
        cv2.circle(out, centre, int(rng.integers(3, 14)), colour, -1)
    out -= out.min()
    return np.clip(out / out.max(), 0.0, 1.0)


def murky(clean: NDArray[np.float32], seed: int = 0) -> NDArray[np.uint8]:
    """Underwater look: red-first attenuation, blue-green backscatter, blur, noise; uint8."""
    import cv2

    rng = np.random.default_rng(seed)
    transmission = np.array([0.25, 0.55, 0.6], np.float32)  # R, G, B
    veil = np.array([0.05, 0.35, 0.4], np.float32)
    img = cv2.GaussianBlur(clean, (0, 0), 1.2) * transmission + veil * (1 - transmission)
    img = img + rng.normal(0, 0.015, img.shape).astype(np.float32)
    return np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8)


@pytest.fixture
def murky_image() -> NDArray[np.uint8]:
    return murky(textured(192, 256))


@pytest.fixture
def textured_tensor() -> Callable[..., torch.Tensor]:
    """``make(seed, (H, W))`` -> a textured RGB image (1, 3, H, W) in [0, 1]."""

    def make(seed: int = 0, size: tuple[int, int] = (128, 160)) -> torch.Tensor:
        return torch.from_numpy(textured(*size, seed=seed)).permute(2, 0, 1)[None].contiguous()

    return make
