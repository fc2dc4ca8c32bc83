"""``logproc map-info``: what a map holds."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from logproc.cli._json import add_json_option, emit_json, to_stdout

EXAMPLES = """\
  logproc map-info site_map                    # frames, points, track length, errors
  logproc map-info site_map --json             # the same as one JSON object on stdout
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("map_dir", type=Path, metavar="MAP_DIR")
    add_json_option(parser, "the map's statistics")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from logproc.mapping.store import open_map

    the_map = open_map(args.map_dir)
    stats = dict(the_map.info.get("statistics", {}))
    centres = the_map.centres_xyz
    lo, hi = centres.min(axis=0), centres.max(axis=0)
    pts = the_map.points_xyz
    seen = [int((idx >= 0).sum()) for idx in the_map.point_index]
    info = {
        "map_dir": str(args.map_dir),
        "frames": len(the_map.frames),
        "points": len(pts),
        **{k: stats[k] for k in ("mean_track_length", "mean_reprojection_error_px", "median_reprojection_error_px", "num_observations") if k in stats},
        "frames_with_points": int(sum(1 for n in seen if n > 0)),
        "points_per_frame_median": float(np.median(seen)) if seen else 0.0,
        "camera_path_extent_xyz": (hi - lo).round(4).tolist(),
        "points_extent_xyz": (pts.max(axis=0) - pts.min(axis=0)).round(4).tolist() if len(pts) else [0, 0, 0],
        "extractor": the_map.config.get("features", {}).get("extractor"),
        "input": the_map.info.get("input", {}),
        "build_seconds": the_map.info.get("timings_s", {}),
    }
    if args.json is not None:
        emit_json(args.json, json.dumps(info, indent=2) + "\n")
    if to_stdout(args.json):
        return 0
    for key, value in info.items():
        if isinstance(value, float):
            value = f"{value:.3f}"
        print(f"{key:>30}: {value}")
    return 0
