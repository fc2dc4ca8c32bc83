"""Training the enhancer, self-supervised (the paper's method, no clean images needed).

for each frame, draw a seeded random
homography, enhance the frame crop and its warp, detect + match both with the frozen
detector and matcher (gradients flow to the image through
:mod:`logproc.models.differentiable`), take the true matches and unmatched keypoints from the
homography, and minimise the matcher's assignment NLL (matches + dustbins) plus
``lambda_change`` times the mean squared change from the input; Adam. Two departures, on by
default (see :class:`TrainConfig`): ``resample_noise`` gives each view its own noise, as two
real frames have (two warps of one frame share its noise, and matching the noise then pays);
``validation_pairs`` scores the model after every epoch on real and view pairs of the training
frames with the inference front end (:mod:`logproc.frontend.enhance.validation`), and inference
uses the best epoch, or the initial filter (epoch 0) when no epoch matched better. A third,
``select_initial_filter``: training starts from the identity or a Gaussian blur, whichever
validates best, since the matcher's loss does not reward the smoothing its inliers gain from.
``clamp`` (off) shows the detector the enhanced image clamped to [0, 1], as inference writes
it. Frames are trained at their own scale (``size`` = 1280 at most), the one the pipeline
enhances them at.

CPU budget choices (see ``benchmarks/enhance_train_speed.py``; ~500 frames at <= 480 px must
train in <= 10 min on a 2-core CPU): the network's residual branch runs pixel-unshuffled by
4 (the enhancer's ``downscale``; ~95 % of a step was the full-resolution 64-channel CNN),
training uses ``crop`` x ``crop`` crops of the frames, each epoch draws ``steps_per_epoch``
= 160 pairs (seeded permutations of the frames, repeated for small sets), and the detector
keeps ``max_keypoints`` = 256. The matcher runs all its layers.

The frames, their view pairs and the noise each view gets:
:mod:`logproc.frontend.enhance.training_data`.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from logproc.errors import EnhanceError
from logproc.frontend.enhance.training_data import (
    Image,
    estimate_noise_std,
    load_training_frames,
    random_homography_pair,
    training_source,
)
from logproc.frontend.enhance.validation import (
    InferenceFrontEnd,
    ValidationScore,
    make_inference_front_end,
    score_enhancer,
    validation_set,
)
from logproc.models.enhancer import (
    Checkpoint,
    DataIdentity,
    EnhancerConfig,
    ResidualEnhancer,
    enhance_array,
    load_checkpoint,
    resolve_device,
    save_checkpoint,
)
from logproc.progress import Progress
from logproc.provenance import versions


@dataclass(frozen=True)
class TrainConfig:
    """Self-supervised training of the enhancer (defaults: paper's epochs, lr, lambda)."""

    epochs: int = 10
    lr: float = 1e-4
    lambda_change: float = 1.0  # weight of the mean squared change from the input
    seed: int = 0
    # longest side of the training frames: the enhancer learns at the scale it is applied at,
    # the frames' own, since the noise it removes is per native pixel
    size: int = 1280
    crop: int = 256  # training crop side (a multiple of 32: XFeat's resize is then exact)
    max_frames: int | None = 500  # frames kept from the recordings, evenly spaced
    # pairs per epoch; frames are drawn in seeded permutations, repeated for small sets (each
    # draw is a new homography); None: one pass over the frames
    steps_per_epoch: int | None = 160
    extractor: str = "xfeat"  # frozen front end: xfeat (+ LighterGlue) | aliked (+ LightGlue)
    max_keypoints: int = 256
    matcher_layers: int | None = None  # None: all of the matcher's layers
    match_threshold_px: float = 3.0  # reprojection error of a true match
    unmatched_threshold_px: float = 5.0  # beyond this a keypoint is a dustbin term
    max_corner_shift: float = 0.12  # random homography: corner jitter, fraction of the crop
    max_rotation_deg: float = 10.0
    max_scale_change: float = 0.15  # scale in [1 / (1 + s), 1 + s]
    # std of independent Gaussian noise added to each view ([0, 1] intensities); 0: the frames'
    # own noise only
    view_noise: float = 0.0
    # independent noise per view (Noise2Noise-like): both views are drawn from the frame
    # smoothed by a Gaussian of std ``resample_blur`` px, and each gets its own Gaussian noise
    # of the frame's estimated noise std (:func:`estimate_noise_std`). Without it the two views
    # of a homography pair share the frame's noise, so matching the noise pays and denoising is
    # never learned, although real neighbouring frames have independent noise.
    resample_noise: bool = True
    resample_blur: float = 1.0
    min_keypoints: int = 16  # a pair with fewer keypoints in either view is skipped
    # weight of -log(detection score) of the true matches' keypoints (0: the paper's loss)
    detection_weight: float = 0.0
    # the detector sees the enhanced image clamped to [0, 1], as inference writes it (off:
    # unclamped, XFeat's instance norm undoes any offset, and training can push regions below 0)
    clamp: bool = False
    # real and view pairs of the training frames scored after every epoch with the inference
    # front end at validation_keypoints (logproc.frontend.enhance.validation); inference uses
    # the best epoch, the identity included, since training is not monotone. 0: the last epoch.
    validation_pairs: int = 12
    validation_keypoints: int = 1024
    # the "filter" output starts as the candidate that validates best, the identity or the
    # Gaussian blur of one of the smoothing sigmas (EnhancerConfig.smoothing_sigmas), instead of
    # the identity: the training loss does not reward the smoothing the inference matcher gains
    # from, so from the identity training does not find it. Needs validation_pairs > 0.
    select_initial_filter: bool = True
    model: EnhancerConfig = field(default_factory=EnhancerConfig)
    device: str = "auto"

    def __post_init__(self) -> None:
        if self.crop < 64 or self.crop % 32:
            raise EnhanceError(f"crop must be a multiple of 32 and >= 64, got {self.crop}")
        if self.epochs < 0 or self.lr <= 0 or self.lambda_change < 0:
            raise EnhanceError(
                "epochs >= 0, lr > 0 and lambda >= 0 are required",
                hint=f"got epochs={self.epochs}, lr={self.lr}, lambda={self.lambda_change}",
            )
        if self.resample_blur <= 0 or self.view_noise < 0:
            raise EnhanceError(
                "resample_blur > 0 and view_noise >= 0 are required",
                hint=f"got {self.resample_blur} and {self.view_noise}",
            )
        if self.size < 64:
            raise EnhanceError(f"size must be at least 64 px, got {self.size}")
        if self.validation_pairs < 0 or self.validation_keypoints < 1:
            raise EnhanceError(
                "validation_pairs >= 0 and validation_keypoints >= 1 are required",
                hint=f"got {self.validation_pairs} and {self.validation_keypoints}",
            )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def fingerprint(self) -> str:
        """Short hash of everything that changes the trained weights (not epochs, device)."""
        import hashlib
        import json

        data = {k: v for k, v in self.to_dict().items() if k not in ("epochs", "device")}
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:12]


def _to_tensor(image: Image, device: torch.device) -> torch.Tensor:
    return torch.from_numpy(image).to(device).permute(2, 0, 1).float() / 255.0


def _check_resume(
    checkpoint: Checkpoint, config: TrainConfig, data: DataIdentity, path: Path
) -> None:
    hint = "pass --no-resume (or another -o) to train a new one"
    theirs = {k: v for k, v in checkpoint.train_config.items() if k not in ("epochs", "device")}
    mine = {k: v for k, v in config.to_dict().items() if k not in ("epochs", "device")}
    if theirs != mine:
        changed = sorted(k for k in set(theirs) | set(mine) if theirs.get(k) != mine.get(k))
        raise EnhanceError(
            f"the existing enhancer was trained with another configuration ({', '.join(changed)})",
            path=path,
            hint=hint,
        )
    if not checkpoint.data.same_content(data):
        raise EnhanceError("the existing enhancer was trained on other data", path=path, hint=hint)


def train_enhancer(
    recordings: Sequence[str | Path],
    config: TrainConfig,
    out_path: str | Path,
    *,
    resume: bool = True,
    quiet: bool = False,
) -> Path:
    """Train the enhancer on the recordings' frames; write (and each epoch update) ``out_path``.

    With ``resume``, an existing ``out_path`` of the same configuration and data continues
    from its last finished epoch (a finished one is returned as is).
    """
    if not recordings:
        raise EnhanceError("no training recordings given", hint="pass at least one recording")
    images, data = load_training_frames(
        recordings, size=config.size, max_frames=config.max_frames, quiet=quiet
    )
    return train_enhancer_on_images(images, config, out_path, data=data, resume=resume, quiet=quiet)


def train_enhancer_on_images(
    images: Sequence[Image],
    config: TrainConfig,
    out_path: str | Path,
    *,
    data: DataIdentity | None = None,
    resume: bool = True,
    quiet: bool = False,
    front_end: Any = None,
) -> Path:
    """Train on in-memory RGB uint8 images (already resized); see :func:`train_enhancer`.

    ``front_end`` may pass an already built :class:`~logproc.models.differentiable.FrozenFrontEnd`
    of the same configuration (tests and benchmarks reuse one).
    """
    from logproc.models.differentiable import FrontEndConfig, make_front_end

    out_path = Path(out_path)
    data = data if data is not None else DataIdentity((), len(images))
    if not images:
        raise EnhanceError("no frames to train the enhancer on")
    crop = min(config.crop, min(min(im.shape[:2]) for im in images) // 32 * 32)
    if crop < 64:
        raise EnhanceError(
            f"frames are too small to train on ({min(min(im.shape[:2]) for im in images)} px)",
            hint="frames need at least 64 px per side",
        )
    device = resolve_device(config.device)
    steps_per_epoch = len(images) if config.steps_per_epoch is None else config.steps_per_epoch

    with torch.random.fork_rng(devices=[]):  # seeded init without touching the global RNG
        torch.manual_seed(config.seed)
        model = ResidualEnhancer(config.model)
    model.to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    start_epoch, step, history = 0, 0, []
    selection = _EpochSelection(images, data, config, device)

    if resume and out_path.exists():
        checkpoint = load_checkpoint(out_path)
        _check_resume(checkpoint, config, data, out_path)
        model.load_state_dict(checkpoint.state_dict)
        if checkpoint.optimizer_state is not None:
            optimizer.load_state_dict(checkpoint.optimizer_state)
        start_epoch, step, history = checkpoint.epoch, checkpoint.step, checkpoint.loss_history
        selection.restore(checkpoint)
        if start_epoch >= config.epochs:
            return out_path  # done already

    if front_end is None:
        front_end = make_front_end(
            FrontEndConfig(config.extractor, config.max_keypoints, None, config.matcher_layers),
            device,
        )

    def save(epoch: int) -> None:
        save_checkpoint(
            out_path,
            Checkpoint(
                model_config=config.model,
                state_dict=model.state_dict(),
                train_config=config.to_dict(),
                data=data,
                seed=config.seed,
                epoch=epoch,
                step=step,
                optimizer_state=optimizer.state_dict(),
                loss_history=history,
                versions=versions(),
                validation=selection.scored,
                best_epoch=selection.best_epoch,
                best_state_dict=selection.best_weights(epoch),
            ),
        )

    # estimated once; the smoothed copies are made per step (a blur costs ~1 % of a step) so
    # that the frames are not held twice
    noise_stds = [estimate_noise_std(image) if config.resample_noise else None for image in images]
    if start_epoch == 0:
        selection.score(model, 0)  # the identity: what the raw images give, the reference
        if config.select_initial_filter and config.model.output == "filter":
            selection.select_initial_filter(model)

    total_steps = (config.epochs - start_epoch) * steps_per_epoch
    with Progress("enhancer: train", total=total_steps, quiet=quiet, unit="steps") as progress:
        for epoch in range(start_epoch, config.epochs):
            rng = np.random.default_rng([config.seed, epoch])
            passes = -(-steps_per_epoch // len(images))
            order = np.concatenate([rng.permutation(len(images)) for _ in range(passes)])
            order = order[:steps_per_epoch]
            losses = []
            for index in order:
                frame = int(index)
                source, noise_std = training_source(images[frame], config, noise_stds[frame])
                stats = training_step(
                    model, front_end, optimizer, source, crop, rng, config, device, noise_std
                )
                step += 1
                if stats is not None:
                    losses.append(stats["loss"])
                mean = float(np.mean(losses)) if losses else float("nan")
                progress.advance(
                    note=f"epoch {epoch + 1}/{config.epochs}, loss {mean:.4f}{selection.note()}"
                )
            history.append(float(np.mean(losses)) if losses else float("nan"))
            selection.score(model, epoch + 1)
            save(epoch + 1)
    if not out_path.exists():  # zero epochs asked: still write the (identity) model
        save(start_epoch)
    return out_path


class _EpochSelection:
    """Scores each epoch's model on the validation pairs; keeps the best epoch's weights."""

    def __init__(
        self, images: Sequence[Image], data: DataIdentity, config: TrainConfig, device: torch.device
    ) -> None:
        self.config, self.device = config, device
        lengths = [r.frames for r in data.recordings]
        self.pairs = validation_set(images, lengths, config.validation_pairs, config.seed)
        self.scored: list[dict[str, float]] = []
        self.best_epoch: int | None = None
        self._best: dict[str, torch.Tensor] | None = None
        self._front_end: InferenceFrontEnd | None = None

    def restore(self, checkpoint: Checkpoint) -> None:
        self.scored = [dict(row) for row in checkpoint.validation]
        self.best_epoch = checkpoint.best_epoch
        best = checkpoint.best_state_dict
        self._best = dict(best if best is not None else checkpoint.state_dict)

    def select_initial_filter(self, model: ResidualEnhancer) -> None:
        """Score a Gaussian blur of each smoothing sigma as epoch 0 and start ``model`` from the
        best of them and the identity (scored before)."""
        if not len(self.pairs):
            return
        sigmas = model.config.smoothing_sigmas
        for k, sigma in enumerate(sigmas):
            model.smooth_uniformly(tuple(float(i == k) for i in range(len(sigmas))))
            self.score(model, 0, initial_sigma=sigma)
        if self._best is not None:
            model.load_state_dict(self._best)

    def score(self, model: ResidualEnhancer, epoch: int, initial_sigma: float = 0.0) -> None:
        """Score ``model`` as epoch ``epoch``; the first score (the identity) is the reference
        of the others. ``initial_sigma``: the blur of a candidate initial filter (0: none)."""
        if not len(self.pairs):
            return
        if self._front_end is None:
            self._front_end = make_inference_front_end(
                self.config.extractor, self.config.validation_keypoints, str(self.device)
            )
        score = score_enhancer(
            lambda image: enhance_array(model, image, self.device), self.pairs, self._front_end
        )
        reference = (
            ValidationScore(self.scored[0]["real_inliers"], self.scored[0]["view_correct"])
            if self.scored
            else score
        )
        relative = score.relative_to(reference)
        row = {"epoch": float(epoch), **score.to_dict(), "relative": relative}
        if epoch == 0:
            row["initial_sigma"] = initial_sigma
        self.scored.append(row)
        best = max(self.scored, key=lambda row: row["relative"])  # the earliest of equals
        if best is row:
            self.best_epoch = epoch
            self._best = {k: v.detach().clone() for k, v in model.state_dict().items()}

    def best_weights(self, epoch: int) -> dict[str, torch.Tensor] | None:
        """The best epoch's weights to store beside epoch ``epoch``'s; None when the same."""
        return None if self.best_epoch in (None, epoch) else self._best

    def note(self) -> str:
        if self.best_epoch is None or not self.scored:
            return ""
        last = self.scored[-1]
        return f", validation {last['relative']:.3f} (best: epoch {self.best_epoch})"


def training_step(
    model: ResidualEnhancer,
    front_end: Any,
    optimizer: torch.optim.Optimizer,
    image: Image,
    crop: int,
    rng: np.random.Generator,
    config: TrainConfig,
    device: torch.device,
    noise_std: NDArray[np.float64] | None = None,
) -> dict[str, float] | None:
    """One homography pair: forward, loss, backward, Adam step. None when skipped."""
    loss, stats = pair_loss(model, front_end, image, crop, rng, config, device, noise_std)
    if loss is None:
        return None
    optimizer.zero_grad(set_to_none=True)
    loss.backward()  # type: ignore[no-untyped-call]
    optimizer.step()
    return stats


def pair_loss(
    model: ResidualEnhancer,
    front_end: Any,
    image: Image,
    crop: int,
    rng: np.random.Generator,
    config: TrainConfig,
    device: torch.device,
    noise_std: NDArray[np.float64] | None = None,
) -> tuple[torch.Tensor | None, dict[str, float]]:
    """The training loss of one random homography pair of ``image`` (with gradients).

    ``noise_std`` (C,): std of the independent Gaussian noise each view gets, per channel
    (:func:`training_source`); None: ``config.view_noise`` in every channel.
    """
    from logproc.models.differentiable import assignment_nll, homography_ground_truth

    view0, view1, h_1_from_0 = random_homography_pair(image, crop, rng, config)
    x = torch.stack([_to_tensor(view0, device), _to_tensor(view1, device)])
    std = np.full(x.shape[1], config.view_noise) if noise_std is None else noise_std
    if np.any(std > 0):
        noise = rng.normal(0.0, 1.0, size=tuple(x.shape)) * std.reshape(1, -1, 1, 1)
        x = (x + torch.from_numpy(noise.astype(np.float32)).to(device)).clamp(0.0, 1.0)
    raw = model(x)
    # with `clamp` the detector sees what inference writes: enhance_array clamps to [0, 1]
    y = raw.clamp(0.0, 1.0) if config.clamp else raw
    f0, f1 = front_end(y)
    if min(len(f0), len(f1)) < config.min_keypoints:
        return None, {}
    matches0, matches1 = homography_ground_truth(
        f0.keypoints,
        f1.keypoints,
        torch.from_numpy(h_1_from_0),
        f1.image_size,
        f0.image_size,
        match_threshold_px=config.match_threshold_px,
        unmatched_threshold_px=config.unmatched_threshold_px,
    )
    nll, stats = assignment_nll(front_end.log_assignment(f0, f1), matches0, matches1)
    # on the unclamped output, so a pixel pushed out of range is still pulled back
    change = ((raw - x) ** 2).mean()
    loss = nll + config.lambda_change * change
    if config.detection_weight > 0:
        scores = torch.cat([f0.scores[matches0 >= 0], f1.scores[matches1 >= 0]])
        detection = -torch.log(scores.clamp(min=1e-6)).mean() if len(scores) else loss * 0.0
        loss = loss + config.detection_weight * detection
        stats["detection"] = float(detection.detach())
    stats.update(
        {"loss": float(loss.detach()), "nll": float(nll.detach()), "change": float(change.detach())}
    )
    return loss, stats
