"""Fixtures for the eval tests (helpers in eval_helpers.py); no ../shared."""

from __future__ import annotations

from pathlib import Path

import pytest
from eval_helpers import make_gt, poses_of, write_tum

from logproc.eval.trajectory import Trajectory


@pytest.fixture
def gt() -> Trajectory:
    return make_gt()


@pytest.fixture
def gt_tum(tmp_path: Path, gt: Trajectory) -> Path:
    return write_tum(tmp_path / "gt.tum", gt.stamps_ns.tolist(), poses_of(gt))
