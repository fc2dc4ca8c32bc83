"""``logproc features REC``: extract local features of every frame into a resumable cache."""

from __future__ import annotations

import argparse
import time
import typing
from pathlib import Path
from typing import TYPE_CHECKING

from logproc.errors import FeatureError
from logproc.frontend.config import ExtractorName

if TYPE_CHECKING:
    from logproc.frontend.config import FeaturesConfig

EXAMPLES = """\
  logproc features map.mcap                    # ./map.features-xfeat-512.h5 (resumes)
  logproc features map.mcap --preset aliked-1024 -o map_aliked.h5 --overwrite
"""


#: The names in :mod:`logproc.frontend.features` (EXTRACTORS, PRESETS), from the light config
#: module so that ``--help`` does not import torch; tests/test_cli_help.py checks they agree.
EXTRACTOR_NAMES: tuple[str, ...] = typing.get_args(ExtractorName)
PRESET_NAMES = tuple(sorted(f"{e}-{n}" for e in EXTRACTOR_NAMES for n in (512, 1024, 2048)))


def add_extractor_options(parser: argparse.ArgumentParser) -> None:
    """``--preset`` or ``--extractor`` with overrides (shared with ``logproc match``)."""
    g = parser.add_argument_group("local features")
    g.add_argument(
        "--preset",
        choices=PRESET_NAMES,
        metavar="NAME",
        help=f"named configuration ({', '.join(PRESET_NAMES)}); default xfeat-512",
    )
    g.add_argument("--extractor", choices=EXTRACTOR_NAMES, help="extractor (instead of a preset)")
    g.add_argument("--max-keypoints", type=int, metavar="N", help="keypoints per image")
    g.add_argument(
        "--resize-max",
        type=int,
        metavar="PX",
        help="scale the longest image side down to this before extraction (0: original size)",
    )
    g.add_argument("--detection-threshold", type=float, metavar="T", help="detector threshold")
    g.add_argument("--device", default="auto", help="auto (CUDA when available), cpu or cuda")


def extractor_config_from(args: argparse.Namespace) -> FeaturesConfig:
    """The :class:`FeaturesConfig` the options describe (a preset, then the overrides)."""
    import dataclasses

    from logproc.frontend.features import PRESETS

    if args.preset and args.extractor:
        raise FeatureError("give --preset or --extractor, not both")
    config = PRESETS[args.preset] if args.preset else PRESETS["xfeat-512"]
    config = dataclasses.replace(config, device=args.device)
    if args.extractor:
        config = dataclasses.replace(config, extractor=args.extractor)
    if args.max_keypoints is not None:
        config = dataclasses.replace(config, max_keypoints=args.max_keypoints)
    if args.resize_max is not None:
        config = dataclasses.replace(config, resize_max=args.resize_max or None)
    if args.detection_threshold is not None:
        config = dataclasses.replace(config, detection_threshold=args.detection_threshold)
    return config


def add_reading_options(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("frames")
    g.add_argument("--camera-topic", help="image topic (auto-detected when there is one)")
    g.add_argument("--every-nth", type=int, default=1, metavar="N", help="keep every Nth frame")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="recording (MCAP, ROS 1 bag, ROS 2 bag folder)")
    add_extractor_options(parser)
    add_reading_options(parser)
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        metavar="FEATS.h5",
        help="feature cache (default: ./<recording>.features-<config>.h5)",
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="start the cache afresh (default: resume, skip done frames)"
    )


def run(args: argparse.Namespace) -> int:
    from logproc.files import check_outputs
    from logproc.frontend.feature_cache import FeatureCache, default_name
    from logproc.frontend.features import config_fingerprint, extractor_versions, make_extractor
    from logproc.io import open_recording
    from logproc.progress import Progress, estimate_frames

    config = extractor_config_from(args)
    stem = args.recording.name.split(".")[0] or "recording"
    output: Path = args.output or Path.cwd() / f"{stem}.features-{config.label}.h5"
    check_outputs([args.recording], files=[output], error=FeatureError)
    extractor = make_extractor(config)
    counts: list[int] = []
    seconds = 0.0
    cached = 0
    with (
        open_recording(args.recording, camera_topic=args.camera_topic, every_nth=args.every_nth) as rec,
        FeatureCache(
            output,
            config_fingerprint(config),
            mode="w" if args.overwrite else "a",
            config={"extractor": extractor.name, **config.to_dict()},
            versions=extractor_versions(config),
        ) as cache,
        Progress(f"features {config.label}", quiet=args.quiet) as progress,
    ):
        progress.set_total(estimate_frames(rec), estimated=True)
        for frame in rec.frames():
            name = default_name(frame)
            if name in cache:
                cached += 1
                progress.advance(note="cached")
                continue
            start = time.perf_counter()
            features = extractor.extract(frame.image)
            seconds += time.perf_counter() - start
            cache.put(name, features)
            counts.append(len(features))
            progress.advance()
        total = len(cache)
    print(f"{output}: {total} frames ({len(counts)} extracted, {cached} already cached), {config.label}")
    if counts:
        print(
            f"keypoints per frame: mean {sum(counts) / len(counts):.0f}, min {min(counts)}, "
            f"max {max(counts)}; extraction {1000 * seconds / len(counts):.1f} ms/frame "
            f"on {extractor_device(extractor)}"
        )
    return 0


def extractor_device(extractor: object) -> str:
    device = getattr(extractor, "device", None)
    return str(device) if device is not None else "cpu"
