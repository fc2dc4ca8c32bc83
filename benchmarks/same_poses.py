"""Whether two runs of the benchmark localized every frame the same: per case, the frames whose
status or pose differ between the output MCAPs of two ``logproc bench`` work folders.

    python benchmarks/same_poses.py A_WORK_DIR B_WORK_DIR --configs default[,full] [--atol 1e-9]

A restructuring of the code that changes no behaviour gives 0 differing frames everywhere.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from logproc.io import read_results


def compare(a: Path, b: Path, atol: float) -> tuple[int, int, float]:
    """(frames, frames that differ, largest pose difference in translation)."""
    ra, rb = read_results(a), read_results(b)
    if [r.stamp_ns for r in ra] != [r.stamp_ns for r in rb]:
        return max(len(ra), len(rb)), max(len(ra), len(rb)), float("inf")
    differ, largest = 0, 0.0
    for x, y in zip(ra, rb, strict=True):
        if x.status != y.status or (x.world_from_cam is None) != (y.world_from_cam is None):
            differ += 1
            continue
        if x.world_from_cam is not None and y.world_from_cam is not None:
            dt = float(np.max(np.abs(x.world_from_cam.matrix - y.world_from_cam.matrix)))
            largest = max(largest, dt)
            differ += dt > atol
    return len(ra), differ, largest


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--configs", default="default")
    ap.add_argument("--atol", type=float, default=1e-9)
    args = ap.parse_args()
    bad = 0
    for config in args.configs.split(","):
        for case_dir in sorted((args.a / config).iterdir()):
            out_a = case_dir / f"{config}.mcap"
            out_b = args.b / config / case_dir.name / f"{config}.mcap"
            if not out_a.is_file() or not out_b.is_file():
                print(f"{config} {case_dir.name}: missing output ({out_a.is_file()}, {out_b.is_file()})")
                continue
            n, differ, largest = compare(out_a, out_b, args.atol)
            bad += differ
            print(f"{config} {case_dir.name}: {n} frames, {differ} differ (largest pose difference {largest:.2e})")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
