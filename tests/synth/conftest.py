"""Fixtures for the simulator tests: one small simulation per session (20 + 20 frames,
320x240, the size other tests use), and its plan and scene."""

from __future__ import annotations

from pathlib import Path

import pytest

from logproc.synth import (
    Scene,
    SynthConfig,
    SynthOutput,
    SynthPlan,
    build_site,
    plan_simulation,
    simulate,
)

SMALL = SynthConfig(env="underwater", frames=20, width=320, height=240, seed=3)


@pytest.fixture(scope="session")
def small_sim(tmp_path_factory: pytest.TempPathFactory) -> SynthOutput:
    return simulate(SMALL, tmp_path_factory.mktemp("synth_small"))


@pytest.fixture(scope="session")
def small_plan() -> SynthPlan:
    return plan_simulation(SMALL)


@pytest.fixture(scope="session")
def small_scene(small_plan: SynthPlan) -> Scene:
    return build_site(small_plan)


@pytest.fixture
def out_dir(tmp_path: Path) -> Path:
    return tmp_path / "sim"
