"""Shared helpers of the features benchmarks: bench data, frames, GT poses, results files.

The bench folder is ``--bench-dir``, else ``$LOGPROC_BENCH_DIR``, else ``../shared/bench``
next to the repository. Benchmarks only read it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from logproc.geometry import Pose
from logproc.records import Frame

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
CASES_WITH_SPLIT = ("dino", "pool_survey", "subvo", "subvo_murky", "temple", "temple_murky")


def add_common_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--bench-dir",
        type=Path,
        help="bench folder (default: $LOGPROC_BENCH_DIR or ../shared/bench)",
    )
    parser.add_argument(
        "--threads", type=int, default=2, help="torch threads (default 2: this machine's cores)"
    )
    parser.add_argument(
        "--out", type=Path, help="results JSON (default: benchmarks/results/<script>.json)"
    )


def bench_dir(arg: Path | None) -> Path:
    path = arg or (
        Path(os.environ["LOGPROC_BENCH_DIR"]) if os.environ.get("LOGPROC_BENCH_DIR") else None
    )
    path = path or REPO.parent / "shared" / "bench"
    if not (path / "manifest.json").is_file():
        raise SystemExit(f"{path}: no manifest.json (give --bench-dir or LOGPROC_BENCH_DIR)")
    return path


def manifest(bench: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((bench / "manifest.json").read_text())
    return data


def read_frames(path: Path, *, indices: Iterable[int] | None = None) -> list[Frame]:
    """Frames of a recording (all, or those at ``indices``), via logproc's own reader."""
    from logproc.io import open_recording

    wanted = None if indices is None else set(indices)
    frames = []
    with open_recording(path) as rec:
        for frame in rec.frames():
            if wanted is None or frame.index in wanted:
                frames.append(frame)
                if wanted is not None and len(frames) == len(wanted):
                    break
    return frames


def _ns(text: str) -> int:
    whole, _, frac = text.partition(".")
    return int(whole) * 1_000_000_000 + int((frac + "000000000")[:9])


def read_tum(path: Path) -> dict[int, Pose]:
    """``t tx ty tz qx qy qz qw`` (world_from_cam) -> {stamp ns: pose}."""
    poses = {}
    for line in path.read_text().splitlines():
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        values = [float(v) for v in fields[1:8]]
        poses[_ns(fields[0])] = Pose.from_quat_xyzw(values[3:7], values[0:3])
    return poses


def environment(threads: int) -> dict[str, Any]:
    """What the figures were measured on (no wall-clock time)."""
    import kornia

    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch_threads": threads,
        "torch": torch.__version__,
        "kornia": kornia.__version__,
        "cuda": torch.cuda.is_available(),
        "load_average_at_start": [round(v, 2) for v in load],
    }


def write_results(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    with os.fdopen(fd, "w") as fh:
        json.dump(data, fh, indent=1, sort_keys=True)
        fh.write("\n")
    os.chmod(tmp, 0o644)  # mkstemp creates 0600
    os.replace(tmp, path)
    print(f"results: {path}")


def table(rows: Sequence[Sequence[Any]], header: Sequence[str]) -> str:
    cells = [[str(h) for h in header]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def median_ms(samples: Sequence[float]) -> float:
    return round(1000.0 * float(np.median(np.asarray(samples))), 2)


def random_homography(
    rng: np.random.Generator, width: int, height: int, strength: float = 1.0
) -> NDArray[np.float64]:
    """A random, plausible viewpoint change of an image (width x height): rotation about the
    centre up to 20 deg, scale 0.8-1.25, perspective tilt, shift up to 8 % of the size."""
    cx, cy = (width - 1) / 2, (height - 1) / 2
    angle = np.radians(rng.uniform(-20, 20) * strength)
    scale = np.exp(rng.uniform(np.log(0.8), np.log(1.25)) * strength)
    c, s = np.cos(angle) * scale, np.sin(angle) * scale
    A = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    P = np.eye(3)
    P[2, :2] = rng.uniform(-0.0006, 0.0006, size=2) * strength * 640 / max(width, height)
    T = np.array(
        [
            [1, 0, rng.uniform(-0.08, 0.08) * width],
            [0, 1, rng.uniform(-0.08, 0.08) * height],
            [0, 0, 1],
        ]
    )
    to_centre = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1]])
    back = np.array([[1, 0, cx], [0, 1, cy], [0, 0, 1]])
    H: NDArray[np.float64] = back @ T @ P @ A @ to_centre
    return np.asarray(H / H[2, 2], dtype=np.float64)
