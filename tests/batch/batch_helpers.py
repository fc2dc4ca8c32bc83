"""Helpers of the batch tests: campaign files and the comparison of two outputs."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


def write_campaign(
    path: Path,
    *,
    recipe: Path,
    out_dir: Path,
    missions: Sequence[dict[str, Any]],
    map_recording: Path | None = None,
    map_directory: Path | None = None,
    extra: str = "",
) -> Path:
    """A campaign TOML (absolute paths, so it can live anywhere)."""
    lines = [f'name = "{path.stem}"', f'recipe = "{recipe}"', f'out_dir = "{out_dir}"', extra, "[map]"]
    lines.append(f'recording = "{map_recording}"' if map_recording else f'directory = "{map_directory}"')
    for m in missions:
        lines.append("[[missions]]")
        for key, value in m.items():
            lines.append(f"{key} = {json.dumps(value if not isinstance(value, Path) else str(value))}")
    path.write_text("\n".join(lines) + "\n")
    return path


def results_of(output: Path) -> list[Any]:
    from logproc.io import read_results

    return read_results(output)


def assert_same_results(a: Path, b: Path, tol: float = 1e-9) -> int:
    """Same frames, statuses, inlier counts and poses (to ``tol``); returns the frame count."""
    ra, rb = results_of(a), results_of(b)
    assert [r.stamp_ns for r in ra] == [r.stamp_ns for r in rb]
    assert [r.status for r in ra] == [r.status for r in rb]
    assert [r.num_inliers for r in ra] == [r.num_inliers for r in rb]
    for x, y in zip(ra, rb, strict=True):
        if x.world_from_cam is None:
            assert y.world_from_cam is None
            continue
        assert y.world_from_cam is not None
        np.testing.assert_allclose(x.world_from_cam.rotation, y.world_from_cam.rotation, rtol=0, atol=tol)
        np.testing.assert_allclose(x.world_from_cam.translation, y.world_from_cam.translation, rtol=0, atol=tol)
    return len(ra)


def summary_of(out_dir: Path) -> dict[str, dict[str, Any]]:
    doc = json.loads((out_dir / "summary.json").read_text())
    return {m["name"]: m for m in doc["missions"]}
