"""Mission frames' features: rotated variants for extractors that are not rotation invariant,
read back through a small LRU so memory stays flat along a mission.

A frame's features come in *variants*: the image rotated in-plane by 0, 90, 180 or 270
degrees before extraction, keypoints mapped back to the unrotated image (where poses are
estimated); a matcher sees them where they were extracted (:func:`as_extracted`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from logproc.frontend.feature_cache import FeatureCache
from logproc.frontend.features import Extractor, Features
from logproc.frontend.lru import LruLoader


class WindowedFeatures:
    """Features of mission frames from HDF5 caches (one per frame: chunks may differ), with a
    small LRU in front."""

    def __init__(self, entries: Sequence[tuple[FeatureCache, str]], capacity: int = 256) -> None:
        self.entries = list(entries)
        self._kept: LruLoader[tuple[int, int], Features] = LruLoader(self._load, capacity)
        self._owned: list[FeatureCache] = []

    def add(self, cache: FeatureCache, name: str) -> None:
        self.entries.append((cache, name))

    def own(self, cache: FeatureCache) -> FeatureCache:
        """Close ``cache`` with this source."""
        self._owned.append(cache)
        return cache

    def close(self) -> None:
        for cache in self._owned:
            cache.close()
        self._owned.clear()

    def features(self, index: int, variant: int) -> Features:
        return self._kept((index, variant))

    def has(self, index: int, variant: int) -> bool:
        cache, name = self.entries[index]
        return variant_name(name, variant) in cache

    def _load(self, key: tuple[int, int]) -> Features:
        index, variant = key
        cache, name = self.entries[index]
        return cache.get(variant_name(name, variant))


def variant_name(name: str, variant: int) -> str:
    """Cache key of a rotation variant of a frame's features."""
    return name if variant == 0 else f"{name}@rot{variant}"


def rotate_image(image: NDArray[np.uint8], degrees: int) -> NDArray[np.uint8]:
    """Rotate counter-clockwise by a multiple of 90 degrees (a view, no copy)."""
    return np.rot90(image, k=(degrees // 90) % 4)


def unrotate_keypoints(
    keypoints: NDArray[np.float32], degrees: int, width: int, height: int
) -> NDArray[np.float32]:
    """Keypoints (N, 2) of :func:`rotate_image` output -> pixels of the unrotated image
    (``width`` x ``height``), OpenCV convention."""
    k = (degrees // 90) % 4
    x, y = keypoints[:, 0], keypoints[:, 1]
    if k == 0:
        out = np.stack([x, y], axis=1)
    elif k == 1:
        out = np.stack([width - 1 - y, x], axis=1)
    elif k == 2:
        out = np.stack([width - 1 - x, height - 1 - y], axis=1)
    else:
        out = np.stack([y, height - 1 - x], axis=1)
    return np.asarray(out, dtype=np.float32)


def extract_variants(
    extractor: Extractor, image: NDArray[np.uint8], variants: Sequence[int]
) -> dict[int, Features]:
    """Features of the image rotated by each variant (degrees), keypoints in the unrotated image."""
    h, w = image.shape[:2]
    out = {}
    for v in variants:
        f = extractor.extract(np.ascontiguousarray(rotate_image(image, v)))
        kp = unrotate_keypoints(f.keypoints, v, w, h) if v else f.keypoints
        out[v] = Features(kp, f.scores, f.descriptors, (w, h))
    return out


def as_extracted(features: Features, variant: int) -> Features:
    """A variant's features with their keypoints in the turned image they were extracted from
    (and its size): a matcher that encodes keypoint positions (LightGlue) must see them where
    their descriptors were computed. Same keypoints in the same order; variant 0 unchanged."""
    k = (variant // 90) % 4
    if k == 0:
        return features
    w, h = features.image_size
    turned = (h, w) if k % 2 else (w, h)
    # turning the upright image back by -variant gives the turned one: the same mapping, inverted
    kp = unrotate_keypoints(features.keypoints, 360 - 90 * k, *turned)
    return Features(kp, features.scores, features.descriptors, turned)
