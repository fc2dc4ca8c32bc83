"""Evaluation: the paper's metrics, evo's APE / RPE, reports, plots and the benchmark runner.

``evaluate(gt, est, EvalConfig(...), results=...)`` scores two
:class:`~logproc.eval.trajectory.Trajectory` objects; :mod:`logproc.eval.sources` reads them
from TUM files and recordings; :mod:`logproc.eval.report` and :mod:`logproc.eval.plots` write
the outputs; :mod:`logproc.bench` runs configurations over the bench cases.
"""

from __future__ import annotations

from logproc.eval.metrics import (
    DEFAULT_THRESHOLDS,
    EvalConfig,
    EvalResult,
    Threshold,
    evaluate,
    rotation_errors_deg,
)
from logproc.eval.trajectory import Trajectory

__all__ = [
    "DEFAULT_THRESHOLDS",
    "EvalConfig",
    "EvalResult",
    "Threshold",
    "Trajectory",
    "evaluate",
    "rotation_errors_deg",
]
