"""Shared fixtures. Tests never read ../shared: they make their own data."""

from __future__ import annotations

import os

import pytest

# Deterministic, and no downloads (model weights come from installed wheels).
os.environ.setdefault("HF_HUB_OFFLINE", "1")


@pytest.fixture(autouse=True)
def _no_bench_dir(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("LOGPROC_BENCH_DIR", raising=False)
