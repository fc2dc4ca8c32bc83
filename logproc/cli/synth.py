"""``logproc synth``: simulate a survey and a mission of a site, with exact ground truth."""

from __future__ import annotations

import argparse

from logproc.errors import SynthError

EXAMPLES = """\
  logproc synth --env underwater --out sim/    # 60 + 60 frames, 640x480, mcap-ros2
  logproc synth --env planetary --out mars/ --frames 100 --size 480x360 --seed 4
  logproc synth --env indoor --out hall/ --strength 2 --format bag1
"""

_ENVS = ("underwater", "planetary", "indoor", "clear")
_FORMATS = ("mcap-ros2", "mcap-protobuf", "bag1", "bag2")
_TERRAINS = ("underwater", "planetary", "indoor", "clear", "tiles", "hall", "rubble", "plain")
_PATTERNS = ("loop", "reverse", "cross")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", choices=_ENVS, default="underwater", help="environment (default underwater)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    parser.add_argument("--frames", type=int, default=60, metavar="N", help="frames per pass (map and mission; default 60)")
    parser.add_argument(
        "--mission-frames", type=int, default=None, metavar="N",
        help="frames of the mission pass (default: --frames); a longer loop circles the same block more times",
    )
    parser.add_argument("--size", default="640x480", metavar="WxH", help="image size WxH (default 640x480)")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    parser.add_argument(
        "--strength", type=float, default=None, metavar="X",
        help="degradation strength: 0 clean, 1 the environment's look (default), up to 5",
    )
    parser.add_argument("--map-strength", type=float, default=None, metavar="X", help="strength of the map pass (default: --strength)")
    parser.add_argument(
        "--strength-variation", type=float, default=0.0, metavar="F",
        help="0-1: the mission's strength varies smoothly by up to this fraction (default 0)",
    )
    parser.add_argument("--format", dest="fmt", choices=_FORMATS, default="mcap-ros2", help="container (default mcap-ros2)")
    parser.add_argument("--terrain", choices=_TERRAINS, default=None, help="the ground (default: the environment's own)")
    parser.add_argument("--relief", type=float, default=1.0, metavar="X", help="scale of the large-scale relief, 0-5 (default 1)")
    parser.add_argument("--boulders", type=float, default=0.0, metavar="N", help="big rocks per m^2, 0-2 (default 0)")
    parser.add_argument(
        "--texture", nargs="+", default=None, metavar="IMAGE",
        help="a photo to use as the ground texture (several: a mosaic of them)",
    )
    parser.add_argument("--texture-scale", type=float, default=None, metavar="M", help="metres per photo pixel (lays the photos as a mosaic)")
    parser.add_argument(
        "--texture-oblique", default=None, metavar="HFOV,PITCH",
        help="the photos were taken at PITCH deg below the horizon with a HFOV deg lens: rectify them to a top view",
    )
    parser.add_argument("--map-altitude", type=float, default=2.0, metavar="M", help="survey altitude (default 2.0)")
    parser.add_argument("--mission-altitude", type=float, default=2.6, metavar="M", help="mission altitude (default 2.6)")
    parser.add_argument("--map-tilt", type=float, default=0.0, metavar="DEG", help="survey camera tilt from nadir (default 0)")
    parser.add_argument("--mission-tilt", type=float, default=12.0, metavar="DEG", help="mission camera tilt from nadir (default 12)")
    parser.add_argument("--mission-pattern", choices=_PATTERNS, default="loop", help="mission path: loop, reverse (the survey's lanes backwards) or cross (default loop)")
    parser.add_argument("--rate", type=float, default=5.0, metavar="HZ", help="camera rate, 5-20 Hz (default 5)")
    parser.add_argument("--imu-rate", type=float, default=100.0, metavar="HZ", help="IMU rate in Hz (default 100)")
    parser.add_argument("--mission-heading", type=float, default=15.0, metavar="DEG", help="mission heading off the survey's, degrees (default 15)")
    parser.add_argument("--jpeg-quality", type=int, default=90, metavar="Q", help="JPEG quality (default 90)")
    parser.add_argument("--overwrite", action="store_true", help="render again even if the outputs are up to date")


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480)."""
    parts = text.lower().split("x")
    try:
        width, height = (int(p) for p in parts)
    except ValueError as err:
        raise SynthError(f"bad --size {text!r}", hint="write it as WIDTHxHEIGHT, e.g. 640x480") from err
    return width, height


def parse_pair(text: str | None, option: str) -> tuple[float, float] | None:
    """``"55,18"`` -> (55.0, 18.0); None stays None."""
    if text is None:
        return None
    try:
        a, b = (float(p) for p in text.split(","))
    except ValueError as err:
        raise SynthError(f"bad {option} {text!r}", hint="write two numbers, e.g. 55,18") from err
    return a, b


def run(args: argparse.Namespace) -> int:
    from logproc.files import check_outputs
    from logproc.synth.mission import SynthConfig, simulate

    check_outputs(list(args.texture or []), folders=[args.out], error=SynthError)
    width, height = parse_size(args.size)
    texture = None if not args.texture else (args.texture[0] if len(args.texture) == 1 else tuple(args.texture))
    config = SynthConfig(
        env=args.env,
        frames=args.frames,
        mission_frames=args.mission_frames,
        width=width,
        height=height,
        seed=args.seed,
        strength=args.strength,
        map_strength=args.map_strength,
        strength_variation=args.strength_variation,
        fmt=args.fmt,
        texture=texture,
        texture_m_per_px=args.texture_scale,
        texture_oblique=parse_pair(args.texture_oblique, "--texture-oblique"),
        terrain=args.terrain,
        relief=args.relief,
        boulders=args.boulders,
        map_altitude_m=args.map_altitude,
        mission_altitude_m=args.mission_altitude,
        map_tilt_deg=args.map_tilt,
        mission_tilt_deg=args.mission_tilt,
        mission_pattern=args.mission_pattern,
        rate_hz=args.rate,
        imu_rate_hz=args.imu_rate,
        mission_heading_deg=args.mission_heading,
        jpeg_quality=args.jpeg_quality,
    )
    out = simulate(config, args.out, overwrite=args.overwrite, quiet=args.quiet)
    state = "up to date, nothing rendered" if out.skipped else "written"
    print(f"{out.out_dir}: {config.env}, {config.frames} + {config.resolved_mission_frames} frames {width}x{height}, {state}")
    for label, path in (
        ("map", out.map_path),
        ("mission", out.mission_path),
        ("mission GT", out.mission_gt_path),
        ("map GT (TUM)", out.map_gt_tum),
        ("mission GT (TUM)", out.mission_gt_tum),
        ("scene", out.scene_json),
    ):
        print(f"  {label:17s} {path}")
    return 0
