"""``logproc enhancer train REC [REC ...] -o ENHANCER.pt`` and ``logproc enhancer info FILE``.

Trains the self-supervised image enhancer (see :mod:`logproc.frontend.enhance.apply`) on the frames of
the given recordings; no clean images are needed. Checkpoints every epoch; rerunning the same
command resumes (or returns at once when the training is finished).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from logproc.errors import EnhanceError
from logproc.files import check_outputs

if TYPE_CHECKING:
    from logproc.models.enhancer import Checkpoint

EXAMPLES = """\
  logproc enhancer train mission.mcap -o enhancer.pt   # self-supervised, no clean images
  logproc enhancer train map.mcap mission.bag -o enhancer.pt --epochs 10 --lr 1e-4 --lambda 1
  logproc enhancer info enhancer.pt            # config, data hashes, loss per epoch
"""


def configure(parser: argparse.ArgumentParser) -> None:
    actions = parser.add_subparsers(dest="enhancer_action", metavar="ACTION", required=True)
    train = actions.add_parser(
        "train",
        help="train an enhancer on the frames of one or more recordings",
        description="Train the residual enhancer I = I' + f(I') self-supervised: random "
        "homographies of each frame, matched by a frozen XFeat + LighterGlue (or ALIKED + "
        "LightGlue), loss = matcher assignment NLL + lambda * mean squared change.",
    )
    _common(train)
    train.add_argument("recordings", nargs="+", metavar="REC", help="recordings to train on")
    train.add_argument("-o", "--output", type=Path, required=True, metavar="ENHANCER.pt")
    train.add_argument("--epochs", type=int, default=10, help="epochs (default 10)")
    train.add_argument("--lr", type=float, default=1e-4, help="Adam learning rate (default 1e-4)")
    train.add_argument(
        "--lambda",
        dest="lambda_change",
        type=float,
        default=1.0,
        help="weight of the mean squared change from the input (default 1)",
    )
    train.add_argument(
        "--max-frames", type=int, default=500, help="frames used, evenly spaced (default 500)"
    )
    train.add_argument(
        "--size",
        type=int,
        default=1280,
        help="longest side frames are resized to, at most (default 1280: train at the scale "
        "the enhancer is applied at, the frames' own)",
    )
    train.add_argument(
        "--crop", type=int, default=256, help="training crop side, multiple of 32 (default 256)"
    )
    train.add_argument(
        "--steps-per-epoch",
        type=int,
        default=160,
        help="frames drawn per epoch (default 160; 0: every frame)",
    )
    train.add_argument("--max-keypoints", type=int, default=256, help="keypoints per view")
    train.add_argument(
        "--validation-pairs",
        type=int,
        default=12,
        help="real and view pairs scored after every epoch; the best epoch (the initial "
        "filter included) is the one used (default 12; 0: no validation, the last epoch is used)",
    )
    train.add_argument(
        "--clamp",
        action="store_true",
        help="the detector sees the enhanced image clamped to [0, 1], as inference writes it",
    )
    train.add_argument(
        "--resample-noise",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="each view of a pair gets its own noise, of the frame's estimated level, on the "
        "smoothed frame (default; --no-resample-noise: the views share the frame's noise)",
    )
    train.add_argument(
        "--select-initial-filter",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="start from the identity or the Gaussian blur of one of the smoothing sigmas, "
        "whichever validates best (default; filter form and validation pairs only)",
    )
    train.add_argument("--extractor", choices=("xfeat", "aliked"), default="xfeat")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument(
        "--downscale",
        type=int,
        default=4,
        help="the CNN runs pixel-unshuffled by this factor (1: full resolution, the paper's)",
    )
    train.add_argument(
        "--residual-form",
        choices=("filter", "affine", "pixels"),  # models.enhancer.OUTPUTS, without torch
        default="filter",
        help="f's output: per-cell colour transform + weights of smoothed copies of the input "
        "(filter, default), the colour transform only (affine), or the pixels themselves",
    )
    train.add_argument(
        "--detection-weight",
        type=float,
        default=None,
        help="weight of -log(detection score) of the true matches' keypoints "
        "(default: the library default; 0: the paper's loss)",
    )
    train.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda")
    train.add_argument(
        "--no-resume", action="store_true", help="start over even if the output exists"
    )
    info = actions.add_parser("info", help="show an enhancer file's configuration and data")
    _common(info)
    info.add_argument("model", type=Path, metavar="ENHANCER.pt")


def _common(parser: argparse.ArgumentParser) -> None:
    # SUPPRESS: given before the action, the outer parser's value must not be overwritten
    parser.add_argument("--quiet", "-q", action="store_true", default=argparse.SUPPRESS)
    parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    if args.enhancer_action == "info":
        return _info(args)
    from logproc.frontend.enhance.train import TrainConfig, train_enhancer
    from logproc.models.enhancer import EnhancerConfig, load_checkpoint

    check_outputs(args.recordings, files=[args.output], error=EnhanceError)
    extra = {} if args.detection_weight is None else {"detection_weight": args.detection_weight}
    config = TrainConfig(
        **extra,
        epochs=args.epochs,
        lr=args.lr,
        lambda_change=args.lambda_change,
        seed=args.seed,
        size=args.size,
        crop=args.crop,
        max_frames=args.max_frames if args.max_frames > 0 else None,
        steps_per_epoch=args.steps_per_epoch if args.steps_per_epoch > 0 else None,
        extractor=args.extractor,
        max_keypoints=args.max_keypoints,
        validation_pairs=args.validation_pairs,
        clamp=args.clamp,
        resample_noise=args.resample_noise,
        select_initial_filter=args.select_initial_filter,
        model=dataclasses.replace(
            EnhancerConfig(), downscale=args.downscale, output=args.residual_form
        ),
        device=args.device,
    )
    out = train_enhancer(
        args.recordings, config, args.output, resume=not args.no_resume, quiet=args.quiet
    )
    checkpoint = load_checkpoint(out)
    if not args.quiet:
        last = checkpoint.loss_history[-1] if checkpoint.loss_history else float("nan")
        print(
            f"enhancer -> {out} (epoch {checkpoint.epoch}/{config.epochs}, "
            f"{checkpoint.data.frame_count} frames, last epoch loss {last:.4f}; "
            f"{_inference_note(checkpoint)})",
            file=sys.stderr,
        )
    return 0


def _inference_note(checkpoint: Checkpoint) -> str:
    if checkpoint.best_epoch is None:
        return "not validated: the last epoch is used"
    start = (
        f"the {checkpoint.initial_sigma:g} px blur"
        if checkpoint.initial_sigma > 0
        else "the identity"
    )
    best = checkpoint.validation_row(checkpoint.best_epoch)
    assert best is not None  # a best epoch is one that was scored
    if checkpoint.best_epoch == 0:
        return (
            f"no epoch matched better than {start} training started from: it is used, "
            f"{best['relative']:.3f} x raw"
        )
    return (
        f"epoch {checkpoint.best_epoch} is used, validation {best['relative']:.3f} x raw "
        f"(started from {start})"
    )


def _candidate(row: dict[str, float]) -> str:
    sigma = row.get("initial_sigma", 0.0)
    return f" (blur {sigma:g} px)" if sigma > 0 else ""


def _info(args: argparse.Namespace) -> int:
    from logproc.models.enhancer import load_checkpoint

    ck = load_checkpoint(args.model)
    print(f"enhancer {args.model}")
    print(f"  architecture: {dataclasses.asdict(ck.model_config)}")
    print(f"  trained: epoch {ck.epoch}, step {ck.step}, seed {ck.seed}")
    if ck.loss_history:
        print("  loss per epoch: " + ", ".join(f"{x:.4f}" for x in ck.loss_history))
    if ck.validation:
        print(
            "  validation per epoch (x raw; real inliers, view matches): "
            + ", ".join(
                f"{int(r['epoch'])}{_candidate(r)}: {r['relative']:.3f} ({r['real_inliers']:.0f}, "
                f"{r['view_correct']:.0f})"
                for r in ck.validation
            )
        )
    print(f"  inference: {_inference_note(ck)}")
    print(f"  data: {ck.data.frame_count} frames")
    for rec in ck.data.recordings:
        print(f"    {rec.path}: {rec.frames} frames, sha256 {rec.sha256[:16]}")
    config = {k: v for k, v in ck.train_config.items() if k != "model"}
    print("  config: " + ", ".join(f"{k}={v}" for k, v in sorted(config.items())))
    print("  versions: " + ", ".join(f"{k} {v}" for k, v in sorted(ck.versions.items())))
    return 0
