"""Shared fixtures. Tests never read ../shared: they make their own data."""

from __future__ import annotations

import os

import pytest

# Deterministic, and no downloads (model weights come from installed wheels).
os.environ.setdefault("HF_HUB_OFFLINE", "1")


@pytest.fixture(autouse=True)
def _no_bench_dir(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("LOGPROC_BENCH_DIR", raising=False)


# --- a small simulated mission with its map, shared by the pipeline and stage tests -------

@pytest.fixture(scope="session")
def test_recipe(tmp_path_factory: pytest.TempPathFactory) -> object:
    """The default recipe scaled down for 320x240 test missions."""
    from logproc.recipes import load_recipe

    path = tmp_path_factory.mktemp("recipe") / "test.toml"
    path.write_text(
        'extends = "default"\nname = "test"\n'
        "[features]\nmax_keypoints = 512\nresize_max = 320\n"
        "[map]\nneighbours = 6\ncovisible_pairs = 2\n"
        "[retrieval]\ntop_k = 4\nnum_clusters = 16\n"
        "[global_match]\nmin_inliers = 30\n"
    )
    return load_recipe(path)


@pytest.fixture(scope="session")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> object:
    """20 survey + 20 mission frames of a mildly turbid underwater site (SynthOutput)."""
    from logproc.synth.mission import SynthConfig, simulate

    out = tmp_path_factory.mktemp("sim")
    return simulate(SynthConfig(env="underwater", frames=20, width=320, height=240, seed=3, strength=0.5), out)


@pytest.fixture(scope="session")
def simulated_map(simulated: object, test_recipe: object, tmp_path_factory: pytest.TempPathFactory) -> object:
    """The map of the simulated survey (MapBuild)."""
    from logproc.mapping.build import build_map

    return build_map(simulated.map_path, tmp_path_factory.mktemp("map") / "map", test_recipe, quiet=True)  # type: ignore[attr-defined]
