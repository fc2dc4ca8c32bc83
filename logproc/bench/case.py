"""One bench case through the pipelines: build (or reuse) the map, localize the query."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from logproc.localization.run import localize
from logproc.mapping.build import build_map, map_fingerprint
from logproc.recipes import Recipe, load_recipe


@dataclass(frozen=True)
class CaseRun:
    """One map + localize run (the benchmark runner's unit)."""

    output: Path
    map_dir: Path
    timings_s: dict[str, float]
    num_frames: int


def run_case(
    map_recording: Path,
    query_recording: Path,
    recipe: str | Recipe,
    work_dir: Path,
    *,
    quiet: bool = True,
    overwrite: bool = False,
    map_root: Path | None = None,
) -> CaseRun:
    """Build (or reuse) the map, localize the query recording; per-stage seconds included.

    Maps go to ``map_root`` (default ``work_dir``) named after their configuration, so runs
    of recipes that differ only after mapping share one map."""
    the_recipe = load_recipe(recipe) if isinstance(recipe, str) else recipe
    work_dir = Path(work_dir)
    root = Path(map_root) if map_root is not None else work_dir
    map_dir = root / f"map-{map_fingerprint(the_recipe)}"
    start = time.perf_counter()
    built = build_map(Path(map_recording), map_dir, the_recipe, overwrite=overwrite, quiet=quiet)
    map_seconds = time.perf_counter() - start
    output = work_dir / f"{the_recipe.name}.mcap"
    loc = localize(Path(query_recording), map_dir, output, the_recipe, overwrite=overwrite, quiet=quiet)
    timings = {f"map_{k}": v for k, v in built.timings_s.items()}
    timings["map_total"] = map_seconds
    timings.update(loc.timings_s)
    timings["localize_total"] = sum(loc.timings_s.values())
    return CaseRun(output, map_dir, timings, loc.num_frames)
