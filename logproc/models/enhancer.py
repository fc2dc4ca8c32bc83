"""The environment-aware image enhancer ``I = I' + f(I')`` and its checkpoints.

``f`` is a light residual CNN (the paper's: a head convolution, 3 residual blocks of 64
channels, a tail convolution), fully convolutional, so any image size works. ``downscale``
runs it on a pixel-unshuffled image (space-to-depth by ``r``): the same blocks and channels,
``r**2`` times fewer positions and an ``r`` times wider receptive field; at ``r = 4`` a
training step is ~20x cheaper (95 % of a full-resolution step was this CNN), which is what
makes training fit the CPU budget (``benchmarks/enhance_train_speed.py``). Its output is, by
default, a local filter per cell (bilinearly upsampled): a colour transform (3x3 matrix +
offset) and a weight for each of a few Gaussian-smoothed copies of the input,
``f(I') = M I' + b + sum_k a_k (G_k * I' - I')``; ``output="affine"`` is the colour transform
alone, ``output="pixels", downscale=1`` the paper's network writing the residual pixels
directly (see :class:`EnhancerConfig` for why not by default).

A checkpoint (``torch.save`` of plain types and tensors, loadable with ``weights_only=True``)
records the model configuration, the training configuration, the training data's identity
(recording paths, content hashes, frame count), the seed, versions, epoch/step, the model
weights and the optimizer state for resume, and the validation of every epoch with the
weights of the best one (``best_epoch``; 0 is the initial filter, the identity or the blur
chosen before training), which inference uses.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 - the usual torch alias
from numpy.typing import NDArray
from torch import nn

from logproc import files
from logproc.errors import EnhanceError
from logproc.provenance import versions as provenance_versions

__all__ = [
    "CHECKPOINT_FORMAT",
    "Checkpoint",
    "DataIdentity",
    "EnhancerConfig",
    "RecordingIdentity",
    "ResidualEnhancer",
    "enhance_array",
    "gaussian_blur",
    "load_checkpoint",
    "load_enhancer",
    "resolve_device",
    "save_checkpoint",
]

#: Written into every checkpoint; a file without it is not an enhancer checkpoint.
CHECKPOINT_FORMAT = "logproc-enhancer"
CHECKPOINT_VERSION = 2  # 2: validation, best_epoch, best_state_dict


#: f's output parameterisations (see :class:`EnhancerConfig`).
OUTPUTS = ("affine", "filter", "pixels")


@dataclass(frozen=True)
class EnhancerConfig:
    """Architecture of ``f``: ``num_blocks`` residual blocks of ``channels`` channels."""

    channels: int = 64
    num_blocks: int = 3
    downscale: int = 4  # pixel-unshuffle factor r; 1 = the paper's full-resolution f
    # f's output is scaled by this constant: with Adam every weight moves by ~lr per step, and
    # unscaled, one step at lr 1e-4 changed a murky frame by ~10 % of its contrast (RMS 0.0025
    # against a gray std of 0.027), far outside the region where the gradient holds.
    residual_scale: float = 0.1
    # "affine": f(I') = M(I') I' + b(I'), a 3x3 colour matrix and an offset per r x r cell,
    # bilinearly upsampled; "pixels": f writes every pixel (pixel shuffle). With downscale > 1,
    # "pixels" has per-phase weights that print a fixed 4x4-periodic texture in image
    # coordinates; the matcher then finds "matches" between identical pixels of two frames
    # (measured: homography-pair correct matches fell from 330 to 150 while RANSAC inliers on
    # real pairs rose, fake static matches). The affine output cannot add texture of its own.
    output: str = "filter"
    # "filter": the affine transform plus, per cell, a weight for each of the Gaussian-smoothed
    # copies of the input (sigmas ``smoothing_sigmas`` px): f(I') = M I' + b + sum_k a_k (G_k * I'
    # - I'). Positive weights denoise, negative ones sharpen; like "affine" it only reweights
    # the input's own content, so it cannot print texture either. The frames' white noise is
    # what starves the matcher (a 1-1.5 px Gaussian blur raised real-pair inliers on every murky
    # case: benchmarks/results/enhance_classical.json), and a colour transform cannot smooth.
    smoothing_sigmas: tuple[float, ...] = (0.7, 1.5, 3.0)

    def __post_init__(self) -> None:
        if self.output not in OUTPUTS:
            raise EnhanceError(
                f"unknown enhancer output {self.output!r}", hint=f"one of {', '.join(OUTPUTS)}"
            )
        if self.output == "filter" and (
            not self.smoothing_sigmas or min(self.smoothing_sigmas) <= 0
        ):
            raise EnhanceError(
                f"the filter output needs positive smoothing sigmas, got {self.smoothing_sigmas}"
            )
        if self.channels < 1 or self.num_blocks < 0 or self.downscale < 1:
            raise EnhanceError(
                f"invalid enhancer architecture {self}",
                hint="channels >= 1, num_blocks >= 0, downscale >= 1",
            )
        if not self.residual_scale > 0:
            raise EnhanceError(f"residual_scale must be > 0, got {self.residual_scale}")


class _ResidualBlock(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = x + self.conv2(F.relu(self.conv1(x)))
        return out


class ResidualEnhancer(nn.Module):
    """``I = I' + f(I')`` on RGB images (B, 3, H, W) in [0, 1]; any H, W; not clamped.

    ``f`` = head conv -> residual blocks -> tail conv, on the pixel-unshuffled image; its output
    is a local filter (``output="filter"``: colour transform + smoothing weights), a local
    colour transform (``"affine"``) or the pixels themselves (``"pixels"``).

    The tail is zero-initialised, so a fresh model is the identity (the regulariser's
    optimum); training may start from a uniform blur instead (:meth:`smooth_uniformly`).
    """

    def __init__(self, config: EnhancerConfig | None = None) -> None:
        super().__init__()
        self.config = config if config is not None else EnhancerConfig()
        r2 = self.config.downscale**2
        c = self.config.channels
        self.head = nn.Conv2d(3 * r2, c, 3, padding=1)
        self.blocks = nn.Sequential(*[_ResidualBlock(c) for _ in range(self.config.num_blocks)])
        outputs = {
            "affine": 12,
            "filter": 12 + len(self.config.smoothing_sigmas),
            "pixels": 3 * r2,
        }[self.config.output]
        self.tail = nn.Conv2d(c, outputs, 3, padding=1)
        with torch.no_grad():
            for param in self.tail.parameters():
                param.zero_()

    def smooth_uniformly(self, weights: tuple[float, ...]) -> None:
        """Set ``f`` to ``sum_k weights[k] (G_k * I' - I')`` everywhere (``output="filter"``).

        ``weights`` (one per smoothing sigma): all zero is the identity, a one-hot the Gaussian
        blur of that sigma. Only the tail changes (its bias; its weights are zeroed).
        """
        sigmas = self.config.smoothing_sigmas
        if self.config.output != "filter" or len(weights) != len(sigmas):
            raise EnhanceError(
                f"uniform smoothing needs the filter output and {len(sigmas)} weights, "
                f"got {self.config.output!r} and {len(weights)}"
            )
        bias = self.tail.bias
        assert bias is not None  # nn.Conv2d's default
        with torch.no_grad():
            for param in self.tail.parameters():
                param.zero_()
            for k, weight in enumerate(weights):
                bias[12 + k] = weight / self.config.residual_scale

    def residual(self, x: torch.Tensor) -> torch.Tensor:
        """``f(x)``: (B, 3, H, W) -> (B, 3, H, W)."""
        r = self.config.downscale
        h, w = x.shape[-2:]
        pad_h, pad_w = (-h) % r, (-w) % r
        if pad_h or pad_w:
            # reflect keeps the border statistics; replicate for images smaller than the pad
            mode = "reflect" if min(h, w) > max(pad_h, pad_w) else "replicate"
            x = F.pad(x, (0, pad_w, 0, pad_h), mode=mode)
        y = F.pixel_unshuffle(x, r) if r > 1 else x
        y = self.tail(self.blocks(F.relu(self.head(y)))) * self.config.residual_scale
        if self.config.output in ("affine", "filter"):
            if r > 1:  # cell centres land on block centres (align_corners=False)
                y = F.interpolate(y, size=x.shape[-2:], mode="bilinear", align_corners=False)
            b, _, hh, ww = y.shape
            matrix = y[:, :9].reshape(b, 3, 3, hh, ww)
            change = torch.einsum("bijhw,bjhw->bihw", matrix, x) + y[:, 9:12]
            if self.config.output == "filter":
                for k, sigma in enumerate(self.config.smoothing_sigmas):
                    change = change + y[:, 12 + k : 13 + k] * (gaussian_blur(x, sigma) - x)
            y = change
        elif r > 1:
            y = F.pixel_shuffle(y, r)
        out: torch.Tensor = y[..., :h, :w]
        return out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4 or x.shape[1] != 3:
            raise EnhanceError(f"the enhancer takes (B, 3, H, W) images, got {tuple(x.shape)}")
        out: torch.Tensor = x + self.residual(x)
        return out


def gaussian_blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of (B, C, H, W), radius ceil(3 sigma), reflected borders."""
    radius = max(1, int(np.ceil(3.0 * sigma)))
    taps = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    kernel = torch.exp(-0.5 * (taps / sigma) ** 2)
    kernel = kernel / kernel.sum()
    c = x.shape[1]
    mode = "reflect" if min(x.shape[-2:]) > radius else "replicate"
    out = F.pad(x, (radius, radius, radius, radius), mode=mode)
    out = F.conv2d(out, kernel.view(1, 1, 1, -1).expand(c, 1, 1, -1), groups=c)
    out = F.conv2d(out, kernel.view(1, 1, -1, 1).expand(c, 1, -1, 1), groups=c)
    return out


def resolve_device(device: str = "auto") -> torch.device:
    """``"auto"`` is CUDA when available, else CPU."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def enhance_array(
    model: ResidualEnhancer, image: NDArray[np.uint8], device: torch.device | None = None
) -> NDArray[np.uint8]:
    """Enhance one uint8 image, (H, W, 3) RGB or (H, W) mono (returned mono, as luma)."""
    device = device if device is not None else next(model.parameters()).device
    mono = image.ndim == 2
    rgb = np.repeat(image[:, :, None], 3, axis=2) if mono else image
    with torch.inference_mode():
        x = torch.from_numpy(np.ascontiguousarray(rgb)).to(device)
        x = x.permute(2, 0, 1)[None].float() / 255.0
        y = model(x).clamp_(0.0, 1.0)[0].permute(1, 2, 0)
        out: NDArray[np.uint8] = (y * 255.0 + 0.5).to(torch.uint8).cpu().numpy()
    if mono:
        luma = 0.299 * out[..., 0] + 0.587 * out[..., 1] + 0.114 * out[..., 2]
        mono_out: NDArray[np.uint8] = np.clip(luma + 0.5, 0, 255).astype(np.uint8)
        return mono_out
    return out


# --------------------------------------------------------------------------- checkpoints


@dataclass(frozen=True)
class RecordingIdentity:
    """One training recording: its path as given, its content hash and frames used."""

    path: str
    sha256: str
    frames: int


@dataclass(frozen=True)
class DataIdentity:
    """What the enhancer was trained on: comparable across runs (no wall-clock time)."""

    recordings: tuple[RecordingIdentity, ...] = ()
    frame_count: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "recordings": [asdict(r) for r in self.recordings],
            "frame_count": self.frame_count,
        }

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> DataIdentity:
        return DataIdentity(
            recordings=tuple(RecordingIdentity(**r) for r in data.get("recordings", [])),
            frame_count=int(data.get("frame_count", 0)),
        )

    def same_content(self, other: DataIdentity) -> bool:
        """Same hashes and frame counts (paths may differ: a moved file is the same data)."""
        mine = [(r.sha256, r.frames) for r in self.recordings]
        theirs = [(r.sha256, r.frames) for r in other.recordings]
        return mine == theirs and self.frame_count == other.frame_count




@dataclass
class Checkpoint:
    """The content of an enhancer file. ``epoch`` counts finished epochs.

    ``state_dict`` is the last epoch's weights (training resumes from them); ``best_state_dict``
    those of ``best_epoch``, the epoch that scored best on the validation pairs (``validation``:
    one dict per scored epoch, epoch 0 the identity and the candidate initial filters), or None
    when that is the last epoch.
    """

    model_config: EnhancerConfig
    state_dict: dict[str, torch.Tensor]
    train_config: dict[str, Any] = field(default_factory=dict)
    data: DataIdentity = field(default_factory=DataIdentity)
    seed: int = 0
    epoch: int = 0
    step: int = 0
    optimizer_state: dict[str, Any] | None = None
    loss_history: list[float] = field(default_factory=list)
    versions: dict[str, str] = field(default_factory=provenance_versions)
    validation: list[dict[str, float]] = field(default_factory=list)
    best_epoch: int | None = None  # None: no validation ran; the last weights are used
    best_state_dict: dict[str, torch.Tensor] | None = None

    @property
    def inference_epoch(self) -> int:
        """The epoch whose weights :meth:`model` returns."""
        return self.epoch if self.best_epoch is None else self.best_epoch

    def validation_row(self, epoch: int) -> dict[str, float] | None:
        """The best-scoring validation row of ``epoch`` (epoch 0 has one per candidate start,
        the earliest of equals wins, as in training); None when that epoch was not scored."""
        rows = [row for row in self.validation if int(row["epoch"]) == epoch]
        return max(rows, key=lambda row: row["relative"]) if rows else None

    @property
    def initial_sigma(self) -> float:
        """The Gaussian blur (std, px) training started from; 0: the identity."""
        row = self.validation_row(0)
        return 0.0 if row is None else float(row.get("initial_sigma", 0.0))

    def model(self, device: torch.device | str = "cpu") -> ResidualEnhancer:
        """The network inference uses (the best validated weights), in eval mode, frozen."""
        net = ResidualEnhancer(self.model_config)
        best = self.best_state_dict
        net.load_state_dict(best if best is not None else self.state_dict)
        net.requires_grad_(False)
        return net.to(device).eval()


def save_checkpoint(path: str | Path, checkpoint: Checkpoint) -> Path:
    """Write ``checkpoint`` to ``path`` atomically (temp file in the same folder + rename)."""
    path = Path(path)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "model_config": asdict(checkpoint.model_config),
        "state_dict": {k: v.detach().cpu() for k, v in checkpoint.state_dict.items()},
        "train_config": dict(checkpoint.train_config),
        "data": checkpoint.data.to_dict(),
        "seed": int(checkpoint.seed),
        "epoch": int(checkpoint.epoch),
        "step": int(checkpoint.step),
        "optimizer_state": checkpoint.optimizer_state,
        "loss_history": [float(x) for x in checkpoint.loss_history],
        "versions": {str(k): str(v) for k, v in checkpoint.versions.items()},
        "validation": [{str(k): float(v) for k, v in row.items()} for row in checkpoint.validation],
        "best_epoch": checkpoint.best_epoch,
        "best_state_dict": None
        if checkpoint.best_state_dict is None
        else {k: v.detach().cpu() for k, v in checkpoint.best_state_dict.items()},
    }
    try:
        with files.atomic_output(path) as handle:
            torch.save(payload, handle)
    except OSError as err:
        raise EnhanceError(f"cannot write the enhancer: {err.strerror}", path=path) from err
    return path


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Read an enhancer file; :class:`EnhanceError` naming the file when it is not one."""
    path = Path(path)
    hint = "train one with `logproc enhancer train REC -o ENHANCER.pt`"
    if not path.is_file():
        raise EnhanceError("no such enhancer file", path=path, hint=hint)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises pickle, zip and runtime errors alike
        raise EnhanceError(
            f"not a readable enhancer checkpoint ({type(err).__name__})", path=path, hint=hint
        ) from err
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise EnhanceError("not a logproc enhancer checkpoint", path=path, hint=hint)
    if int(payload.get("format_version", 0)) > CHECKPOINT_VERSION:
        raise EnhanceError(
            f"checkpoint format {payload.get('format_version')} is newer than this logproc reads",
            path=path,
            hint="upgrade logproc",
        )
    try:
        return Checkpoint(
            model_config=EnhancerConfig(**payload["model_config"]),
            state_dict=dict(payload["state_dict"]),
            train_config=dict(payload.get("train_config", {})),
            data=DataIdentity.from_dict(payload.get("data", {})),
            seed=int(payload.get("seed", 0)),
            epoch=int(payload.get("epoch", 0)),
            step=int(payload.get("step", 0)),
            optimizer_state=payload.get("optimizer_state"),
            loss_history=[float(x) for x in payload.get("loss_history", [])],
            versions={str(k): str(v) for k, v in payload.get("versions", {}).items()},
            validation=[
                {str(k): float(v) for k, v in row.items()} for row in payload.get("validation", [])
            ],
            best_epoch=None if payload.get("best_epoch") is None else int(payload["best_epoch"]),
            best_state_dict=None
            if payload.get("best_state_dict") is None
            else dict(payload["best_state_dict"]),
        )
    except (KeyError, TypeError, ValueError) as err:
        raise EnhanceError(f"incomplete enhancer checkpoint ({err})", path=path, hint=hint) from err


def load_enhancer(path: str | Path, device: str | torch.device = "auto") -> ResidualEnhancer:
    """The trained network of an enhancer file, frozen, on ``device``."""
    dev = resolve_device(device) if isinstance(device, str) else device
    checkpoint = load_checkpoint(path)
    try:
        return checkpoint.model(dev)
    except RuntimeError as err:  # state dict does not fit the recorded architecture
        raise EnhanceError(
            f"weights do not fit the recorded architecture: {err}", path=path
        ) from err
