"""Self-supervised validation of an enhancer: matcher inliers on pairs of its training frames.

Training minimises the matcher's loss on random homography views of single frames, and that
loss is noisy from pair to pair: after an epoch the model can be worse at what matters, the
inliers the inference front end (``logproc.frontend.features`` + ``logproc.frontend.matching``,
not the training's differentiable copy) finds between two images. The training therefore
scores every epoch's model, and the identity before the first, on a fixed, seeded set:

- real pairs: neighbouring frames ``(i, i + 1)`` of one recording, inliers of a fundamental
  matrix RANSAC (OpenCV USAC_MAGSAC, 1.5 px). Independent noise and a true change of view and
  haze, which homography views of one frame do not have;
- view pairs: two views of one frame related by a known homography (:func:`random_view_pair`),
  matches within 3 px of it.

No ground truth is needed. The score of a model is the mean of its two figures relative to the
identity's, so 1.0 is "as good as the raw images". Both images of a pair go through the same
enhancer. The benchmarks (``benchmarks/enhance_common.py``) count with the same functions.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, cast

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "InferenceFrontEnd",
    "ValidationScore",
    "ValidationSet",
    "fundamental_inliers",
    "homography_correct",
    "homography_inliers",
    "make_inference_front_end",
    "random_view_pair",
    "score_enhancer",
    "validation_set",
]

Image = NDArray[np.uint8]
Points = NDArray[np.float32]


def random_view_pair(
    image: Image, rng: np.random.Generator, size: float = 0.8, shift: float = 0.08
) -> tuple[Image, Image, NDArray[np.float64]]:
    """Two views of one frame related by a known homography, without black borders.

    ``view0`` is the central ``size`` crop; ``view1`` (same size) samples the frame through the
    crop's corners each moved by up to ``shift`` of the frame size, which stay inside the frame
    (a border would be a textureless region no real pair has, and edges detectors latch on).
    Returns view0, view1 and ``H_1_from_0`` (3, 3), OpenCV pixel centres.
    """
    h, w = image.shape[:2]
    cw, ch = int(w * size), int(h * size)
    x0, y0 = (w - cw) // 2, (h - ch) // 2
    rect = np.array([[0, 0], [cw - 1, 0], [cw - 1, ch - 1], [0, ch - 1]], np.float64)
    quad = rect + [x0, y0] + rng.uniform(-shift, shift, (4, 2)) * [w, h]
    quad = np.clip(quad, 0, [w - 1, h - 1])
    view0 = np.ascontiguousarray(image[y0 : y0 + ch, x0 : x0 + cw])
    src_from_1 = cv2.getPerspectiveTransform(rect.astype(np.float32), quad.astype(np.float32))
    view1 = cv2.warpPerspective(
        image, src_from_1, (cw, ch), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    )
    src_from_0 = np.array([[1, 0, x0], [0, 1, y0], [0, 0, 1]], np.float64)
    h_1_from_0 = np.linalg.inv(src_from_1) @ src_from_0
    return view0, np.asarray(view1, np.uint8), h_1_from_0 / h_1_from_0[2, 2]


def fundamental_inliers(p0: Points, p1: Points) -> int:
    """Inliers of a fundamental-matrix RANSAC between matched pixels (M, 2) and (M, 2)."""
    if len(p0) < 8:
        return 0
    _, mask = cv2.findFundamentalMat(p0, p1, cv2.USAC_MAGSAC, 1.5, 0.999, 10000)
    return 0 if mask is None else int(mask.sum())


def homography_inliers(p0: Points, p1: Points) -> int:
    """Inliers of a homography RANSAC (3 px) between matched pixels."""
    if len(p0) < 4:
        return 0
    _, mask = cv2.findHomography(p0, p1, cv2.USAC_MAGSAC, 3.0)
    return 0 if mask is None else int(mask.sum())


def homography_correct(
    p0: Points, p1: Points, h_1_from_0: NDArray[np.float64], threshold_px: float = 3.0
) -> int:
    """Matches whose view-0 pixel, mapped by the true homography, lands within threshold."""
    if len(p0) == 0:
        return 0
    proj = cv2.perspectiveTransform(p0[None].astype(np.float64), h_1_from_0)[0]
    return int((np.linalg.norm(proj - p1, axis=1) < threshold_px).sum())


@dataclass
class InferenceFrontEnd:
    """The pipeline's extractor + matcher, as localization runs them."""

    extractor: Any
    matcher: Any

    def matched(self, a: Image, b: Image) -> tuple[Points, Points]:
        """Matched pixels (M, 2) in ``a`` and (M, 2) in ``b``."""
        from logproc.frontend.matching import matched_keypoints

        fa, fb = self.extractor.extract(a), self.extractor.extract(b)
        return matched_keypoints(fa, fb, self.matcher.match(fa, fb))


def make_inference_front_end(
    extractor: str = "xfeat", max_keypoints: int = 1024, device: str = "auto"
) -> InferenceFrontEnd:
    """``extractor`` with its glue (XFeat + LighterGlue, ALIKED + LightGlue)."""
    from logproc.frontend.config import ExtractorName, FeaturesConfig, MatchingConfig
    from logproc.frontend.features import make_extractor
    from logproc.frontend.matching import make_matcher

    config = FeaturesConfig(cast(ExtractorName, extractor), max_keypoints=max_keypoints, device=device)
    return InferenceFrontEnd(make_extractor(config), make_matcher(MatchingConfig(), extractor))


@dataclass(frozen=True)
class ValidationSet:
    """``real_pairs``: neighbouring frames; ``view_pairs``: (view0, view1, H_1_from_0)."""

    real_pairs: tuple[tuple[Image, Image], ...]
    view_pairs: tuple[tuple[Image, Image, NDArray[np.float64]], ...]

    def __len__(self) -> int:
        return len(self.real_pairs) + len(self.view_pairs)


@dataclass(frozen=True)
class ValidationScore:
    """Mean per pair: fundamental inliers of the real pairs, correct matches of the views."""

    real_inliers: float
    view_correct: float

    def relative_to(self, reference: ValidationScore) -> float:
        """Mean of the two figures as fractions of ``reference``'s (1.0: as good)."""
        figures = (
            (self.real_inliers, reference.real_inliers),
            (self.view_correct, reference.view_correct),
        )
        ratios = [mine / theirs for mine, theirs in figures if theirs > 0]
        return float(np.mean(ratios)) if ratios else 1.0

    def to_dict(self) -> dict[str, float]:
        return {"real_inliers": self.real_inliers, "view_correct": self.view_correct}


def validation_set(
    images: Sequence[Image], sequence_lengths: Sequence[int], pairs: int, seed: int = 0
) -> ValidationSet:
    """Up to ``pairs`` real pairs and ``pairs`` view pairs, evenly spread over ``images``.

    ``sequence_lengths``: how many of ``images``, in order, come from each recording (a pair
    never spans two recordings); empty means one recording.
    """
    lengths = list(sequence_lengths) if sequence_lengths else [len(images)]
    starts: list[int] = []
    offset = 0
    for length in lengths:
        starts.extend(range(offset, offset + length - 1))
        offset += length
    real: list[tuple[Image, Image]] = []
    if starts and pairs > 0:
        picks = np.linspace(0, len(starts) - 1, min(pairs, len(starts))).round().astype(int)
        real = [(images[starts[k]], images[starts[k] + 1]) for k in picks]
    rng = np.random.default_rng([seed, 7])
    views: list[tuple[Image, Image, NDArray[np.float64]]] = []
    if images and pairs > 0:
        picks = np.linspace(0, len(images) - 1, min(pairs, len(images))).round().astype(int)
        views = [random_view_pair(images[i], rng) for i in picks]
    return ValidationSet(tuple(real), tuple(views))


def score_enhancer(
    enhance: Callable[[Image], Image], data: ValidationSet, front: InferenceFrontEnd
) -> ValidationScore:
    """The :class:`ValidationScore` of ``enhance`` on ``data``."""
    real = [fundamental_inliers(*front.matched(enhance(a), enhance(b))) for a, b in data.real_pairs]
    views = []
    for view0, view1, h_1_from_0 in data.view_pairs:
        p0, p1 = front.matched(enhance(view0), enhance(view1))
        views.append(homography_correct(p0, p1, h_1_from_0))
    return ValidationScore(
        float(np.mean(real)) if real else 0.0, float(np.mean(views)) if views else 0.0
    )
