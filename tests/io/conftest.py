"""Fixtures for the io tests (helpers in io_fixtures.py)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from io_fixtures import NAMES, Spec, write_recording


@pytest.fixture
def make_recording(tmp_path: Path) -> Callable[..., Spec]:
    """``make(fmt, name=None, **write_recording options) -> Spec`` inside tmp_path."""

    def make(fmt: str = "mcap-ros2", name: str | None = None, **kwargs: object) -> Spec:
        return write_recording(tmp_path / (name or NAMES[fmt]), fmt, **kwargs)  # type: ignore[arg-type]

    return make
