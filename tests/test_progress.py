from __future__ import annotations

import io

from logproc.progress import Progress


def test_progress_lines_rate_eta_and_no_repeat() -> None:
    out = io.StringIO()
    with Progress("work", total=4, stream=out, interval_s=0.0) as p:
        for _ in range(4):
            p.advance()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("work: 1/4 frames") and "ETA" in lines[0]
    assert lines[-1].startswith("work: 4/4 frames")
    assert len(lines) == 4  # the final state is not printed twice


def test_quiet_prints_nothing() -> None:
    out = io.StringIO()
    with Progress("work", total=3, stream=out, quiet=True) as p:
        p.advance(3)
    assert out.getvalue() == ""
