"""Applying an enhancer: classical baselines and the learned, self-supervised one.

``enhancer = make_enhancer(EnhanceConfig(method="clahe"))`` then ``enhance_frames(frames,
enhancer)`` yields the frames with enhanced images (same stamps, topic, camera). Methods are
an explicit registry (:data:`ENHANCERS`): ``none``, ``clahe``, ``grayworld``, ``blur`` and
``learned`` (a model file from :func:`logproc.frontend.enhance.train.train_enhancer`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, cast

import cv2
import numpy as np
from numpy.typing import NDArray

from logproc.errors import EnhanceError
from logproc.frontend.config import EnhanceConfig, EnhanceMethod
from logproc.models.enhancer import (
    enhance_array,
    load_checkpoint,
    resolve_device,
)
from logproc.provenance import content_digest
from logproc.records import Frame

if TYPE_CHECKING:
    from logproc.frontend.enhance.train import TrainConfig

Image = NDArray[np.uint8]


class Enhancer(Protocol):
    """Turns one uint8 image, (H, W) mono or (H, W, 3) RGB, into one of the same shape."""

    name: str

    def enhance(self, image: Image) -> Image: ...

    def describe(self) -> dict[str, str]:
        """Configuration recorded in outputs."""
        ...



class NoEnhancer:
    """The identity: the raw images."""

    name = "none"

    def enhance(self, image: Image) -> Image:
        return image

    def describe(self) -> dict[str, str]:
        return {"method": self.name}


class ClaheEnhancer:
    """Contrast-limited adaptive histogram equalisation of the lightness (CIE L*a*b* L)."""

    name = "clahe"

    def __init__(self, clip_limit: float = 2.0, tiles: int = 8) -> None:
        self.clip_limit = clip_limit
        self.tiles = tiles
        self._clahe = cv2.createCLAHE(clipLimit=clip_limit, tileGridSize=(tiles, tiles))

    def enhance(self, image: Image) -> Image:
        if image.ndim == 2:
            return np.asarray(self._clahe.apply(image), dtype=np.uint8)
        lab = cv2.cvtColor(image, cv2.COLOR_RGB2LAB)
        lab[..., 0] = self._clahe.apply(np.ascontiguousarray(lab[..., 0]))
        return np.asarray(cv2.cvtColor(lab, cv2.COLOR_LAB2RGB), dtype=np.uint8)

    def describe(self) -> dict[str, str]:
        return {"method": self.name, "clip_limit": str(self.clip_limit), "tiles": str(self.tiles)}


class GrayWorldEnhancer:
    """Gray-world white balance: scale each channel so its mean is the mean of all channels."""

    name = "grayworld"

    def enhance(self, image: Image) -> Image:
        if image.ndim == 2:
            return image
        rgb = image.astype(np.float32)
        means = rgb.reshape(-1, 3).mean(axis=0)
        gains = means.mean() / np.maximum(means, 1.0)
        out: Image = np.clip(rgb * gains + 0.5, 0, 255).astype(np.uint8)
        return out

    def describe(self) -> dict[str, str]:
        return {"method": self.name}


class GaussianBlurEnhancer:
    """A Gaussian blur of std ``sigma`` px: suppresses the white noise that starves the matcher.

    On the murky benchmark cases a 1-1.5 px blur raised XFeat + LighterGlue inliers on real and
    homography pairs (benchmarks/results/enhance_classical.json); the learned enhancer's
    training starts from such a blur when it validates better than the identity.
    """

    name = "blur"

    def __init__(self, sigma: float = 1.0) -> None:
        if not sigma > 0:
            raise EnhanceError(f"the blur's sigma must be > 0, got {sigma}")
        self.sigma = sigma

    def enhance(self, image: Image) -> Image:
        return np.asarray(cv2.GaussianBlur(image, (0, 0), self.sigma), dtype=np.uint8)

    def describe(self) -> dict[str, str]:
        return {"method": self.name, "sigma": str(self.sigma)}


class LearnedEnhancer:
    """The trained residual CNN of an enhancer file (CUDA when available)."""

    name = "learned"

    def __init__(self, model_path: str | Path, device: str = "auto") -> None:
        self.model_path = Path(model_path)
        self.device = resolve_device(device)
        self.checkpoint = load_checkpoint(self.model_path)
        self.sha256 = content_digest(self.model_path)
        try:
            self.model = self.checkpoint.model(self.device)
        except RuntimeError as err:
            raise EnhanceError(
                f"weights do not fit the recorded architecture: {err}", path=self.model_path
            ) from err

    def enhance(self, image: Image) -> Image:
        return enhance_array(self.model, image, self.device)

    def describe(self) -> dict[str, str]:
        return {
            "method": self.name,
            "model": str(self.model_path),
            "epoch": str(self.checkpoint.epoch),
            "inference_epoch": str(self.checkpoint.inference_epoch),  # 0: the initial filter
            "initial_sigma": str(self.checkpoint.initial_sigma),  # 0: the identity
            "sha256": self.sha256,
            "trained_on": ",".join(r.sha256[:12] for r in self.checkpoint.data.recordings),
        }


def _none(config: EnhanceConfig) -> Enhancer:
    return NoEnhancer()


def _clahe(config: EnhanceConfig) -> Enhancer:
    return ClaheEnhancer(config.clahe_clip_limit, config.clahe_tiles)


def _grayworld(config: EnhanceConfig) -> Enhancer:
    return GrayWorldEnhancer()


def _blur(config: EnhanceConfig) -> Enhancer:
    return GaussianBlurEnhancer(config.blur_sigma)


def _learned(config: EnhanceConfig) -> Enhancer:
    if not config.model:
        raise EnhanceError(
            "the learned enhancer needs a model file",
            hint="train one with `logproc enhancer train REC -o ENHANCER.pt` and pass it",
        )
    return LearnedEnhancer(config.model, config.device)


#: method name -> factory. Explicit: a new method is one line here.
ENHANCERS: Mapping[str, Callable[[EnhanceConfig], Enhancer]] = {
    "none": _none,
    "clahe": _clahe,
    "grayworld": _grayworld,
    "blur": _blur,
    "learned": _learned,
}


def make_enhancer(config: EnhanceConfig) -> Enhancer:
    """The enhancer ``config`` names; :class:`EnhanceError` for an unknown method."""
    try:
        factory = ENHANCERS[config.method]
    except KeyError:
        raise EnhanceError(
            f"unknown enhancement method {config.method!r}",
            hint=f"choose one of {', '.join(ENHANCERS)}",
        ) from None
    return factory(config)


def enhance_frames(frames: Iterable[Frame], enhancer: Enhancer) -> Iterator[Frame]:
    """The frames with their images enhanced; every other field unchanged. Lazy."""
    for frame in frames:
        yield dataclasses.replace(frame, image=enhancer.enhance(frame.image))


def prepare_enhancer(
    method: str,
    model: str | Path | None = None,
    *,
    train_on: Sequence[str | Path] = (),
    work_dir: str | Path | None = None,
    train_config: TrainConfig | None = None,
    device: str = "auto",
    quiet: bool = False,
    base: EnhanceConfig | None = None,
) -> Enhancer:
    """The enhancer of ``method`` and ``model`` (the classical methods' parameters from
    ``base``).

    For ``learned`` without a model file, train one on ``train_on`` (the map recording) into
    ``work_dir / "enhancer-<config hash>.pt"``; an existing file of the same configuration and
    data is reused (training resumes or is skipped).
    """
    from logproc.frontend.enhance.train import TrainConfig, train_enhancer

    if method != "learned" or model:
        return make_enhancer(
            dataclasses.replace(base or EnhanceConfig(), method=cast(EnhanceMethod, method), model=str(model) if model else "", device=device)
        )
    if not train_on or work_dir is None:
        raise EnhanceError(
            "the learned enhancer needs a model file or a recording to train on",
            hint="set `model = PATH` in the recipe's [enhance] table",
        )
    config = train_config if train_config is not None else TrainConfig(device=device)
    out = Path(work_dir) / f"enhancer-{config.fingerprint()}.pt"
    train_enhancer(train_on, config, out, resume=True, quiet=quiet)
    return LearnedEnhancer(out, device)


def recipe_enhancer(
    config: EnhanceConfig,
    train_on: Sequence[Path],
    work_dir: Path,
    *,
    seed: int,
    quiet: bool,
    model: str | None = None,
) -> Enhancer | None:
    """A recipe's enhancer (None for ``method = "none"``). A learned enhancer uses ``model``,
    else the config's model file, else is trained on ``train_on`` once and cached in
    ``work_dir``."""
    if config.method == "none":
        return None
    from logproc.frontend.enhance.train import TrainConfig

    train = TrainConfig(epochs=config.train_epochs, max_frames=config.train_max_frames, seed=seed)
    return prepare_enhancer(
        config.method, model or config.model or None, train_on=list(train_on), work_dir=work_dir,
        train_config=train, device=config.device, quiet=quiet, base=config,
    )
