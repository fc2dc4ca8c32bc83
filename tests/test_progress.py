from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from logproc.progress import Progress, estimate_frames


class Clock:
    """A hand-driven clock: progress lines without timing the test."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_progress_lines_rate_eta_and_no_repeat() -> None:
    out = io.StringIO()
    with Progress("work", total=4, stream=out, interval_s=0.0) as p:
        for _ in range(4):
            p.advance()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("work: 1/4 frames (25 %)") and "ETA" in lines[0]
    assert lines[-1].startswith("work: 4 frames in ")
    assert len(lines) == 4  # the final state is not printed twice


def test_quiet_prints_nothing() -> None:
    out = io.StringIO()
    with Progress("work", total=3, stream=out, quiet=True) as p:
        p.advance(3)
    assert out.getvalue() == ""


def test_eta_follows_the_recent_rate_not_a_slow_start() -> None:
    clock, out = Clock(), io.StringIO()
    p = Progress("match", total=1000, stream=out, interval_s=0.0, clock=clock)
    clock.t += 60.0  # a minute to load a model, then 10 items/s
    p.advance()
    for _ in range(400):
        clock.t += 0.1
        p.advance()
    assert p.rate() == pytest.approx(10.0)  # over the last 30 s only
    assert p.eta_s() == pytest.approx(59.9)
    assert out.getvalue().splitlines()[-1] == "match: 401/1000 frames (40 %), 10.00/s, ETA 1:00"
    p.close()
    assert out.getvalue().splitlines()[-1] == "match: 401 frames in 1:40 (4.01/s)"


def test_estimated_and_late_totals() -> None:
    clock, out = Clock(), io.StringIO()
    p = Progress("features", stream=out, interval_s=0.0, clock=clock)
    clock.t += 1.0
    p.advance()
    assert out.getvalue().splitlines()[-1] == "features: 1 frames, 1.00/s"  # no total: no ETA
    p.set_total(3, estimated=True)
    clock.t += 1.0
    p.advance()
    assert out.getvalue().splitlines()[-1] == "features: 2/~3 frames (67 %), 1.00/s, ETA ~0:01"
    clock.t += 2.0
    p.advance(2)  # the estimate was short
    assert out.getvalue().splitlines()[-1] == "features: 4 frames, 1.00/s"


def test_wrap_takes_the_length_as_total() -> None:
    out = io.StringIO()
    with Progress("items", stream=out, interval_s=0.0, unit="items") as p:
        assert list(p.wrap([1, 2, 3])) == [1, 2, 3]
    assert p.total == 3 and out.getvalue().splitlines()[0].startswith("items: 1/3 items")


def test_estimate_frames_from_the_index(tmp_path: Path) -> None:
    from logproc.geometry import Camera
    from logproc.io import RecordingWriter, open_recording

    path = tmp_path / "r.mcap"
    t0, dt = 1_700_000_000_000_000_000, 100_000_000
    with RecordingWriter(path, "mcap-ros2") as w:
        for i in range(21):  # 10 Hz over 2 s
            w.write_image("/cam", t0 + i * dt, t0 + i * dt, np.zeros((4, 4), np.uint8), "cam")
            w.write_camera_info("/info", t0 + i * dt, t0 + i * dt, Camera(4, 4, 2, 2, 1.5, 1.5), "cam")
    cases = [
        ({}, 21),
        ({"every_nth": 2}, 11),
        ({"max_rate_hz": 2.0}, 5),
        ({"start_ns": t0 + 5 * dt, "end_ns": t0 + 15 * dt}, 10),
    ]
    for options, want in cases:
        with open_recording(path, **options) as rec:  # type: ignore[arg-type]
            assert estimate_frames(rec) == want, options
            assert abs(len(list(rec.frames())) - want) <= 1
