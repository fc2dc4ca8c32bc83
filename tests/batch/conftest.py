"""Fixtures for the batch tests: three small simulated missions of one site (8 frames,
320x240), a recipe small enough to localize one in a few seconds that still leaves work for
the temporal and refinement steps, and one local Ray instance (2 CPUs) for every test."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

# min_inliers 85 leaves some frames to temporal matching and refinement, so chunked runs
# test the sequential part across chunk boundaries. The refinement's bundle adjustment is
# off: on these tiny maps pycolmap can abort on a one-observation track (see the report).
TEST_RECIPE = """\
extends = "default"
name = "batch-test"
[features]
max_keypoints = 256
resize_max = 320
[map]
neighbours = 3
covisible_pairs = 1
[retrieval]
top_k = 2
num_clusters = 8
[global_match]
min_inliers = 85
[temporal]
window = 4
[refine]
min_inliers = 15
bundle_adjust = false
"""
#: mission image degradation per simulated mission: same site and path, different images
STRENGTHS = (0.3, 0.5, 0.7)


@pytest.fixture(scope="session")
def recipe_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("batch_recipe") / "batch-test.toml"
    path.write_text(TEST_RECIPE)
    return path


@pytest.fixture(scope="session")
def missions(tmp_path_factory: pytest.TempPathFactory) -> list[Any]:
    """Three simulations of the same site (seed, map pass identical); use the first's map."""
    from logproc.synth.mission import SynthConfig, simulate

    root = tmp_path_factory.mktemp("batch_sim")
    return [
        simulate(
            SynthConfig(env="underwater", frames=8, width=320, height=240, seed=3, strength=s, map_strength=0.5),
            root / f"m{i}",
        )
        for i, s in enumerate(STRENGTHS)
    ]


@pytest.fixture(scope="session")
def corrupt_mission(tmp_path_factory: pytest.TempPathFactory, missions: list[Any]) -> Path:
    """A mission MCAP cut off after its first few kilobytes."""
    path = tmp_path_factory.mktemp("batch_bad") / "corrupt.mcap"
    path.write_bytes(Path(missions[0].mission_path).read_bytes()[:5000])
    return path


@pytest.fixture(scope="session")
def ray_instance() -> Iterator[Any]:
    """One local Ray instance for the session (starting one costs ~10 s)."""
    import ray  # a test dependency (make setup installs '.[dev,ray]'): never skipped

    ray.init(num_cpus=2, include_dashboard=False, object_store_memory=200 * 1024 * 1024, logging_level="WARNING")
    yield ray
    ray.shutdown()


@pytest.fixture(scope="session")
def local_run(
    tmp_path_factory: pytest.TempPathFactory, missions: list[Any], corrupt_mission: Path, recipe_file: Path
) -> dict[str, Any]:
    """`logproc batch` (local executor) on a campaign that builds its map from the map
    recording: three good missions (two with ground truth), a corrupt one and a missing one."""
    import contextlib
    import io

    from batch_helpers import write_campaign

    from logproc.cli import main

    root = tmp_path_factory.mktemp("batch_local")
    campaign = write_campaign(
        root / "local.toml",
        recipe=recipe_file,
        out_dir=root / "out",
        map_recording=missions[0].map_path,
        missions=[
            {"name": "m0", "recording": missions[0].mission_path, "ground_truth": missions[0].mission_gt_tum},
            {"name": "m1", "recording": missions[1].mission_path, "ground_truth": missions[1].mission_gt_path},
            {"name": "m2", "recording": missions[2].mission_path},
            {"name": "bad", "recording": corrupt_mission},
            {"name": "missing", "recording": root / "no-such-mission.mcap"},
        ],
    )
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        rc = main(["batch", str(campaign), "--quiet"])
    return {"rc": rc, "stdout": stdout.getvalue(), "campaign": campaign, "out": root / "out", "root": root}
