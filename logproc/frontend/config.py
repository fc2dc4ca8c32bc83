"""The front end's settings, one dataclass per stage; a recipe's ``[features]``, ``[matching]``,
``[enhance]`` and ``[retrieval]`` tables are these.

Kept apart from the stages' code so that reading a recipe imports no network library.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

from logproc.validate import check_choices, check_ranges

#: the extractors, matchers, enhancers and global descriptors the stages' registries hold
#: (tests check both agree)
ExtractorName = Literal["xfeat", "aliked", "aliked-n16rot", "disk", "sift"]
MatcherName = Literal["auto", "lighterglue", "lightglue", "nn-mutual"]
EnhanceMethod = Literal["none", "clahe", "grayworld", "blur", "learned"]
DescriptorName = Literal["vlad", "mean"]


@dataclass(frozen=True)
class FeaturesConfig:
    """How to extract local features.

    ``resize_max``: the longest image side is scaled down to at most this many pixels before
    extraction (never up; ``None`` keeps the original size); keypoints are mapped back.
    ``detection_threshold``: ``None`` keeps the extractor's own default (XFeat 0.05 on its heatmap;
    ALIKED and DISK: top-``max_keypoints`` maxima; SIFT contrast threshold 0.02).
    ``device``: ``"auto"`` (CUDA when available), ``"cpu"``, ``"cuda"``, ``"cuda:1"``…
    ``query_rotations_deg``: in-plane rotations (multiples of 90) of each mission frame tried
    in global matching, for extractors that are not rotation invariant; with
    ``rotate_on_failure`` only for frames the upright image does not localize.
    """

    extractor: ExtractorName = "xfeat"
    max_keypoints: int = 1024
    resize_max: int | None = 640
    detection_threshold: float | None = None
    device: str = "auto"
    query_rotations_deg: tuple[int, ...] = (0,)
    rotate_on_failure: bool = False

    def __post_init__(self) -> None:
        from logproc.errors import RecipeError

        check_choices(self)
        check_ranges(self, positive=("max_keypoints",), non_negative=("detection_threshold",))
        if self.resize_max is not None and self.resize_max < 32:
            raise RecipeError(f"resize_max must be >= 32 pixels, got {self.resize_max}")
        if any(r % 90 for r in self.query_rotations_deg):
            raise RecipeError(f"query_rotations_deg must be multiples of 90, got {self.query_rotations_deg}")

    @property
    def label(self) -> str:
        """Short name for file names, e.g. ``xfeat-512`` or ``sift-1024-r960``."""
        text = f"{self.extractor}-{self.max_keypoints}"
        if self.resize_max != 640:
            text += f"-r{self.resize_max or 'full'}"
        if self.detection_threshold is not None:
            text += f"-t{self.detection_threshold:g}"
        return text

    def to_dict(self) -> dict[str, Any]:
        """The fields that change a frame's features (not ``device``, not the query rotations)."""
        data = dataclasses.asdict(self)
        for key in ("device", "query_rotations_deg", "rotate_on_failure"):
            data.pop(key)
        return data


@dataclass(frozen=True)
class MatchingConfig:
    """How to match.

    ``matcher``: ``auto`` (the glue trained for the extractor, ``nn-mutual`` for SIFT),
    ``lighterglue``, ``lightglue`` or ``nn-mutual``.

    Glue: ``min_score`` is the minimum match probability (LightGlue's ``filter_threshold``);
    ``depth_confidence`` (early stopping) and ``width_confidence`` (point pruning, single pairs
    only) default to the values the weights were published with (``-1`` turns them off);
    ``batch_size`` pairs run per padded forward pass in ``match_many`` -- 1 runs kornia's own
    forward pass per pair, with point pruning, and ``None`` picks 1 on CPU (compute-bound: padding
    saves nothing there, pruning does) and 16 on CUDA; ``cache_size`` other images keep their
    transformer inputs between calls (batched path).

    ``nn-mutual``: ``ratio_test`` is Lowe's distance ratio (``None``: off), ``min_similarity``
    the minimum cosine similarity (``None``: off).
    """

    matcher: MatcherName = "auto"
    min_score: float = 0.1
    depth_confidence: float | None = None
    width_confidence: float | None = None
    batch_size: int | None = None
    cache_size: int = 64
    ratio_test: float | None = 0.9
    min_similarity: float | None = None
    mixed_precision: bool = False
    device: str = "auto"

    def __post_init__(self) -> None:
        check_choices(self)
        check_ranges(
            self, positive=("batch_size", "ratio_test"), non_negative=("cache_size",),
            fraction=("min_score", "min_similarity"),
        )


@dataclass(frozen=True)
class EnhanceConfig:
    """Which enhancer runs before feature extraction.

    ``method``: none | clahe | grayworld | blur | learned. ``model``: the file for
    ``learned``; empty: train one on the map recording (``train_epochs`` epochs over at most
    ``train_max_frames`` frames) and use it for map and mission alike.
    """

    method: EnhanceMethod = "none"
    model: str = ""
    train_epochs: int = 10
    train_max_frames: int = 500
    clahe_clip_limit: float = 2.0
    clahe_tiles: int = 8
    blur_sigma: float = 1.0
    device: str = "auto"

    def __post_init__(self) -> None:
        check_choices(self)
        check_ranges(
            self, positive=("train_epochs", "train_max_frames", "clahe_clip_limit", "clahe_tiles", "blur_sigma")
        )


@dataclass(frozen=True)
class RetrievalConfig:
    """Global descriptors of the map frames and how many a mission frame retrieves."""

    descriptor: DescriptorName = "vlad"
    num_clusters: int = 64
    top_k: int = 10  # N_r

    def __post_init__(self) -> None:
        check_choices(self)
        check_ranges(self, positive=("num_clusters", "top_k"))

    def descriptor_params(self) -> dict[str, Any]:
        """The descriptor's own parameters."""
        return {"num_clusters": self.num_clusters} if self.descriptor == "vlad" else {}
