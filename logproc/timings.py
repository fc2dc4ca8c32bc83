"""Seconds spent per stage: durations only, so no wall-clock time reaches an output."""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field


@dataclass
class Timings:
    """Seconds per stage name, summed over calls."""

    seconds: dict[str, float] = field(default_factory=dict)

    def add(self, stage: str, seconds: float) -> None:
        self.seconds[stage] = self.seconds.get(stage, 0.0) + seconds

    def merge(self, other: Mapping[str, float]) -> None:
        """Add another run's seconds per stage (chunks, phases)."""
        for stage, seconds in other.items():
            self.add(stage, seconds)

    def per_frame(self, frames: int) -> dict[str, float]:
        return {k: v / max(1, frames) for k, v in self.seconds.items()}

    @contextmanager
    def clock(self, stage: str) -> Iterator[None]:
        """Time the block under ``stage``."""
        start = time.perf_counter()
        try:
            yield
        finally:
            self.add(stage, time.perf_counter() - start)
